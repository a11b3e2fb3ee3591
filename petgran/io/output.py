"""The output contract: DIR/fields.xdmf + fields.h5 and DIR/summary.json.

A result set appears as a whole or not at all: it is written into a staging
directory beside DIR and swapped in by renames once complete, replacing what
DIR held (a directory petgran wrote before; anything else there is refused
before any work, :func:`check_target`).  A failed run replaces DIR with a
summary saying so and no fields, so an older converged result never stays
under the name the user asked for.  Staging directories left by a killed
run (their process gone) are removed by the next run into the same parent.
"""
import json
import math
import os
import platform
import shutil
import socket
import tempfile

import numpy as np

from .. import __version__
from ..errors import InputError

FIELDS = ("fields.xdmf", "fields.h5")
SERIES = ("series.xdmf", "series.h5")       # an inertial run's time series
SUMMARY = "summary.json"
_STAGING = ".petgran-staging-"          # + host-pid-random
_staging_now = []                       # staging directories of this process (for an interrupt)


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
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)           # "inf", "nan": strict JSON has no such numbers
    return value


def _is_result(directory):
    """Whether directory holds a petgran result set (or nothing at all)."""
    entries = set(os.listdir(directory))
    if not entries:
        return True
    try:
        with open(os.path.join(directory, SUMMARY)) as handle:
            return "petgran" in json.load(handle) and entries <= set(FIELDS) | set(SERIES) | {SUMMARY}
    except (OSError, ValueError):
        return False


def _remove_stale_staging(parent):
    """Staging directories of this host whose process is gone."""
    prefix = f"{_STAGING}{socket.gethostname()}-"
    for name in os.listdir(parent):
        if not name.startswith(prefix):
            continue
        pid = name[len(prefix):].split("-", 1)[0]
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(os.path.join(parent, name), ignore_errors=True)
        except (ValueError, PermissionError):
            pass


def check_target(directory):
    """Before any work: DIR can be written and holds nothing but an older
    petgran result (InputError otherwise); stale staging is cleaned."""
    directory = os.path.abspath(directory)
    if os.path.exists(directory) and not os.path.isdir(directory):
        raise InputError(f"--out {directory}: exists and is not a directory")
    if os.path.isdir(directory) and not _is_result(directory):
        raise InputError(f"--out {directory}: holds files petgran did not write; choose another directory")
    parent = os.path.dirname(directory)
    try:
        os.makedirs(parent, exist_ok=True)
        os.rmdir(tempfile.mkdtemp(prefix=".petgran-check-", dir=parent))
    except OSError as err:
        raise InputError(f"--out {directory}: cannot write there ({err.strerror})") from None
    _remove_stale_staging(parent)
    return directory


def _staging(directory):
    path = tempfile.mkdtemp(prefix=f"{_STAGING}{socket.gethostname()}-{os.getpid()}-",
                            dir=os.path.dirname(directory))
    _staging_now.append(path)
    return path


def _swap_in(staging, directory):
    """Replace directory by the complete staging directory (two renames)."""
    old = None
    if os.path.exists(directory):
        old = staging + "-old"
        os.rename(directory, old)
    os.rename(staging, directory)
    if old:
        shutil.rmtree(old, ignore_errors=True)


def _write_summary(staging, summary):
    with open(os.path.join(staging, SUMMARY), "w") as handle:
        json.dump(_jsonable({"petgran": __version__, **summary}), handle, indent=2)


_XDMF_TYPES = {1: "Scalar", 2: "Vector", 3: "Tensor"}      # by the rank of a field's values


def _data_item(name, shape, dtype, h5=FIELDS[1]):
    kind = "Int" if np.issubdtype(dtype, np.integer) else "Float"
    return (f'<DataItem DataType="{kind}" Dimensions="{" ".join(map(str, shape))}" Format="HDF" '
            f'Precision="8">{h5}:/{name}</DataItem>')


def _attributes(shapes, center, h5, prefix=""):
    return "".join(
        f'<Attribute Name="{name}" AttributeType="{_XDMF_TYPES[len(shape)]}" Center="{center[name]}">'
        f'{_data_item(prefix + name, shape, dtype, h5)}</Attribute>'
        for name, (shape, dtype) in shapes.items() if name not in ("points", "cells"))


def _mesh_items(shapes, d, h5):
    geometry = {2: "XY", 3: "XYZ"}[d]
    topology = {2: "Triangle", 3: "Tetrahedron"}[d]
    return (f'<Geometry GeometryType="{geometry}">{_data_item("points", *shapes["points"], h5)}</Geometry>'
            f'<Topology TopologyType="{topology}" NumberOfElements="{shapes["cells"][0][0]}" '
            f'NodesPerElement="{d + 1}">{_data_item("cells", *shapes["cells"], h5)}</Topology>')


def _xdmf(shapes, d, center):
    """fields.xdmf over fields.h5's datasets (the layout meshio writes and reads)."""
    return ('<Xdmf Version="3.0"><Domain><Grid Name="Grid">'
            f'{_mesh_items(shapes, d, FIELDS[1])}{_attributes(shapes, center, FIELDS[1])}</Grid></Domain></Xdmf>')


def _series_xdmf(shapes, d, steps):
    """series.xdmf over series.h5: the mesh once, then a grid per time
    [(t, shapes, center)] (the layout of meshio's TimeSeriesWriter, which
    its TimeSeriesReader and ParaView read as an animation)."""
    include = ('<xi:include xpointer="xpointer(//Grid[@Name=&quot;mesh&quot;]/*[self::Topology or '
               'self::Geometry])" />')
    grids = "".join(f'<Grid>{include}<Time Value="{t!r}" />{_attributes(fields, center, SERIES[1], f"{k}/")}</Grid>'
                    for k, (t, fields, center) in enumerate(steps))
    return ('<Xdmf xmlns:xi="http://www.w3.org/2003/XInclude" Version="3.0"><Domain>'
            f'<Grid Name="TimeSeries" GridType="Collection" CollectionType="Temporal">{grids}</Grid>'
            f'<Grid Name="mesh" GridType="Uniform">{_mesh_items(shapes, d, SERIES[1])}</Grid></Domain></Xdmf>')


def _shapes(blocks):
    return {name: (shape, np.int64 if name == "cells" else np.float64) for name, (_, _, shape) in blocks.items()}


def _write_h5(path, comm, groups):
    """Every rank its block of each dataset of ``groups`` [(prefix, blocks)] into path."""
    import h5py
    with h5py.File(path, "w", **({"driver": "mpio", "comm": comm} if comm.size > 1 else {})) as h5:
        for prefix, blocks in groups:
            for name, (start, values, shape) in blocks.items():    # collective: every rank, same order
                dataset = h5.create_dataset(prefix + name, shape=shape,
                                            dtype=np.int64 if name == "cells" else np.float64)
                if len(values):
                    dataset[start:start + len(values)] = values


def check_writer(comm):
    """Several ranks of ``comm`` (mpi4py) can write together (InputError
    otherwise: a run checks it before any work)."""
    import h5py
    if comm.size > 1 and not h5py.get_config().mpi:
        raise InputError("writing from several ranks needs h5py's MPI build (Debian: python3-h5py-mpi)")


def write_blocks(directory, comm, blocks, center, summary, series=()):
    """The output contract written by every rank of ``comm`` (mpi4py) at
    once: ``blocks`` {name: (start, values, global shape)} holds this rank's
    contiguous block of each dataset of the whole mesh — "points" (n, d),
    "cells" (n_cells, d + 1) and the fields, ``center`` {field: "Node" |
    "Cell"} — written in parallel into fields.h5 (h5py's MPI build); rank 0
    writes fields.xdmf and the summary.  ``series`` [(t, field blocks,
    center)]: an inertial run's time series, series.xdmf + series.h5 on the
    same mesh.  As :func:`write`: whole or not at all."""
    check_writer(comm)
    directory = os.path.abspath(directory)
    staging = comm.bcast(_staging(directory) if comm.rank == 0 else None)
    mesh = {name: blocks[name] for name in ("points", "cells")}
    try:
        _write_h5(os.path.join(staging, FIELDS[1]), comm, [("", blocks)])
        if series:
            _write_h5(os.path.join(staging, SERIES[1]), comm,
                      [("", mesh)] + [(f"{k}/", fields) for k, (_, fields, _) in enumerate(series)])
        comm.barrier()
        if comm.rank == 0:
            d = blocks["points"][2][1]
            with open(os.path.join(staging, FIELDS[0]), "w") as handle:
                handle.write(_xdmf(_shapes(blocks), d, center))
            if series:
                with open(os.path.join(staging, SERIES[0]), "w") as handle:
                    handle.write(_series_xdmf(_shapes(mesh), d, [(t, _shapes(fields), c) for t, fields, c in series]))
            _write_summary(staging, summary)
            _swap_in(staging, directory)
    finally:
        discard_staging()


def write_failure(directory, summary):
    """A failed run: directory holds only its summary (no fields)."""
    directory = os.path.abspath(directory)
    staging = _staging(directory)
    try:
        _write_summary(staging, summary)
        _swap_in(staging, directory)
    finally:
        discard_staging()


def discard_staging():
    """Remove this process's staging directories (after a write, or on an interrupt)."""
    while _staging_now:
        shutil.rmtree(_staging_now.pop(), ignore_errors=True)
