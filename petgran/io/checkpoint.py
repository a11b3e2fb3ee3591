"""Checkpoints and snapshots of an inertial run, for a restart that reproduces
the uninterrupted trajectory.

They live in a work directory beside the output directory DIR
(``.DIR.petgran-work``), removed once the run's result set is in place.  A
checkpoint is the whole state (step, time, u, λ, γ — every step depends on
nothing else) and the per-step history: each rank writes its part (its
cells' state, in its own numbering) to a file of that step, and once every
rank has written, rank 0 points ``checkpoint.json`` (the case, the step,
the number of ranks) at them by an atomic rename, so the checkpoint read at
a restart is either the new one or the previous one, whole.  A restart needs
the same case on as many ranks, which partition the mesh as before (checked).
Snapshots are each rank's blocks of the fields written every
``output_every`` steps, written into the time series at the end.
"""
import glob
import json
import os
import shutil

import numpy as np

from ..errors import InputError

POINTER = "checkpoint.json"


def work_directory(out):
    out = os.path.abspath(out)
    return os.path.join(os.path.dirname(out), f".{os.path.basename(out)}.petgran-work")


def _fingerprint(case):
    """The case as the state depends on it (a longer final time may continue a run)."""
    time = {k: v for k, v in case["time"].items() if k != "final_time"}
    return json.dumps({**case, "time": time}, sort_keys=True, default=str)


def _part(work, step, rank):
    return os.path.join(work, f"checkpoint.{step:08d}.r{rank}.npz")


def start(work, case, restart, ranks):
    """The work directory ready for a run (on rank 0): emptied for a new one;
    for a restart, checked to hold a checkpoint of this case written by as
    many ranks (InputError otherwise)."""
    if restart:
        path = os.path.join(work, POINTER)
        if not os.path.exists(path):
            raise InputError(f"--restart: no checkpoint in {work} (run without --restart to start afresh)")
        with open(path) as handle:
            saved = json.load(handle)
        if saved["case"] != _fingerprint(case):
            raise InputError(f"--restart: the checkpoint in {work} is from another case")
        if saved["ranks"] != ranks:
            raise InputError(f"--restart: the checkpoint in {work} was written by {saved['ranks']} rank(s), "
                             f"this run has {ranks}: restart it on as many")
        return
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(os.path.join(work, "snapshots"))


def save(work, case, state, history, cell_ids, comm):
    """Every rank of ``comm`` (mpi4py) its part of the checkpoint of ``state``;
    ``cell_ids``: the global mesh's index of each of its cells."""
    np.savez(_part(work, state.step, comm.rank), step=state.step, time=state.time, velocity=state.velocity,
             stress=state.stress, strain=state.strain, cells=cell_ids,
             history=np.array(history, dtype=float).reshape(-1, 7))
    comm.barrier()                       # every part written before the pointer names them
    if comm.rank == 0:
        pointer = os.path.join(work, POINTER)
        with open(pointer + ".partial", "w") as handle:
            json.dump({"case": _fingerprint(case), "step": state.step, "ranks": comm.size}, handle)
        os.replace(pointer + ".partial", pointer)
    comm.barrier()
    for path in glob.glob(os.path.join(work, f"checkpoint.*.r{comm.rank}.npz")):
        if path != _part(work, state.step, comm.rank):
            os.remove(path)


def load(work, cell_ids, comm):
    """(step, time, velocity, stress, strain, history rows) of this rank's part
    of the checkpoint; InputError on every rank if a rank's cells differ from
    those it had (another partition of the mesh)."""
    from mpi4py import MPI
    with open(os.path.join(work, POINTER)) as handle:
        step = json.load(handle)["step"]
    with np.load(_part(work, step, comm.rank)) as saved:
        moved = not np.array_equal(saved["cells"], cell_ids)
        rows = [tuple(row) for row in saved["history"]]
        history = [(int(r[0]), r[1], r[2], int(r[3]), int(r[4]), r[5], r[6]) for r in rows]
        state = (int(saved["step"]), float(saved["time"]), saved["velocity"].copy(), saved["stress"].copy(),
                 saved["strain"].copy(), history)
    if comm.allreduce(moved, op=MPI.LOR):
        raise InputError(f"--restart: the mesh is partitioned differently from the checkpoint in {work}")
    return state


def save_snapshot(work, rank, step, time, blocks):
    """This rank's blocks {name: (start, values, global shape, centre)} of the fields at a step."""
    arrays = {"time": time}
    for name, (start, values, shape, centre) in blocks.items():
        arrays.update({f"{name}.values": values, f"{name}.start": start, f"{name}.shape": np.array(shape),
                       f"{name}.centre": centre})
    np.savez(os.path.join(work, "snapshots", f"{step:08d}.r{rank}.npz"), **arrays)


def snapshots(work, rank, until_step):
    """[(time, blocks)] of this rank's snapshots up to ``until_step``, in order
    (a restart from an older checkpoint rewrites the later ones)."""
    out = []
    for path in sorted(glob.glob(os.path.join(work, "snapshots", f"*.r{rank}.npz"))):
        if int(os.path.basename(path).split(".")[0]) > until_step:
            continue
        with np.load(path) as saved:
            names = sorted({key.rsplit(".", 1)[0] for key in saved.files if key != "time"})
            blocks = {name: (int(saved[f"{name}.start"]), saved[f"{name}.values"], tuple(saved[f"{name}.shape"]),
                             str(saved[f"{name}.centre"])) for name in names}
            out.append((float(saved["time"]), blocks))
    return out


def finish(work):
    shutil.rmtree(work, ignore_errors=True)
