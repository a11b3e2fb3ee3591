"""Checkpoints and snapshots of an inertial run, for a restart that reproduces
the uninterrupted trajectory.

They live in a work directory beside the output directory DIR
(``.DIR.petgran-work``), removed once the run's result set is in place.  A
checkpoint is the whole state (step, time, u, λ, γ — every step depends on
nothing else) and the per-step history, with the case it belongs to; it is
written to a temporary file and renamed, so a checkpoint is either complete
or the previous one.  Snapshots are the fields written every
``output_every`` steps, assembled into the time series at the end.
"""
import glob
import json
import os
import shutil

import numpy as np

from ..errors import InputError

CHECKPOINT = "checkpoint.npz"


def work_directory(out):
    out = os.path.abspath(out)
    return os.path.join(os.path.dirname(out), f".{os.path.basename(out)}.petgran-work")


def _fingerprint(case):
    """The case as the state depends on it (a longer final time may continue a run)."""
    time = {k: v for k, v in case["time"].items() if k != "final_time"}
    return json.dumps({**case, "time": time}, sort_keys=True, default=str)


def _atomic_savez(path, **arrays):
    partial = path + ".partial.npz"
    np.savez(partial, **arrays)
    os.replace(partial, path)


def start(work, case, restart):
    """The work directory ready for a run: emptied for a new one; for a restart,
    checked to hold a checkpoint of this case (InputError otherwise)."""
    if restart:
        path = os.path.join(work, CHECKPOINT)
        if not os.path.exists(path):
            raise InputError(f"--restart: no checkpoint in {work} (run without --restart to start afresh)")
        with np.load(path) as saved:
            if str(saved["case"]) != _fingerprint(case):
                raise InputError(f"--restart: the checkpoint in {work} is from another case")
        return
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(os.path.join(work, "snapshots"))


def save(work, case, state, history):
    _atomic_savez(os.path.join(work, CHECKPOINT), case=np.array(_fingerprint(case)), step=state.step,
                  time=state.time, velocity=state.velocity, stress=state.stress, strain=state.strain,
                  history=np.array(history, dtype=float).reshape(-1, 7))


def load(work):
    """(step, time, velocity, stress, strain, history rows) of the checkpoint."""
    with np.load(os.path.join(work, CHECKPOINT)) as saved:
        rows = [tuple(row) for row in saved["history"]]
        history = [(int(r[0]), r[1], r[2], int(r[3]), int(r[4]), r[5], r[6]) for r in rows]
        return (int(saved["step"]), float(saved["time"]), saved["velocity"].copy(), saved["stress"].copy(),
                saved["strain"].copy(), history)


def save_snapshot(work, step, time, point_data, cell_data):
    _atomic_savez(os.path.join(work, "snapshots", f"{step:08d}.npz"), time=time,
                  **{f"point_{k}": v for k, v in point_data.items()},
                  **{f"cell_{k}": v for k, v in cell_data.items()})


def snapshots(work, until_step):
    """[(time, point_data, cell_data)] of the snapshots up to ``until_step``, in order
    (a restart from an older checkpoint rewrites the later ones)."""
    out = []
    for path in sorted(glob.glob(os.path.join(work, "snapshots", "*.npz"))):
        if int(os.path.basename(path)[:-4]) > until_step:
            continue
        with np.load(path) as saved:
            point = {k[6:]: saved[k] for k in saved.files if k.startswith("point_")}
            cell = {k[5:]: saved[k] for k in saved.files if k.startswith("cell_")}
            out.append((float(saved["time"]), point, cell))
    return out


def finish(work):
    shutil.rmtree(work, ignore_errors=True)
