"""The output contract (DESIGN.md): fields.xdmf + fields.h5 and summary.json.

Files are written into a fresh sibling directory and moved into place only
when complete, so a failed run never leaves a half-written result.
"""
import json
import os
import platform
import shutil
import tempfile

import meshio
import numpy as np

CONTRACT = ("fields.xdmf", "fields.h5", "summary.json")


def machine():
    """Where a timing was measured."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {"node": platform.node(), "cpu": cpu, "cores": os.cpu_count()}


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


def write(directory, mesh, point_data, summary):
    """Write the fields (vertex data) and the summary atomically into ``directory``."""
    directory = os.path.abspath(directory)
    parent = os.path.dirname(directory)
    os.makedirs(parent, exist_ok=True)
    staging = tempfile.mkdtemp(prefix=".petgran-", dir=parent)
    try:
        cells = [("triangle", mesh.t.T.astype(np.int64))]
        points = mesh.p.T
        meshio.Mesh(points, cells, point_data=point_data).write(os.path.join(staging, "fields.xdmf"))
        with open(os.path.join(staging, "summary.json"), "w") as handle:
            json.dump(_jsonable(summary), handle, indent=2)
        os.makedirs(directory, exist_ok=True)
        for name in CONTRACT:
            os.replace(os.path.join(staging, name), os.path.join(directory, name))
    finally:
        shutil.rmtree(staging, ignore_errors=True)
