"""The history file of a calibration: every iterate, loss and the optimiser state, so that a
calibration can be resumed exactly (JSON, or HDF5 by the file's suffix; no pickle).

JSON stores floats by their shortest round-trip representation, so a resumed calibration
continues from bit-identical iterates and optimiser state.
"""

from __future__ import annotations

import json
import os

import jax
import numpy as np

from ..core.errors import JaxgranError

FORMAT = "jaxgran-fit-1"


def encode_tree(tree) -> list[dict]:
    """The leaves of a pytree of arrays as plain lists with their dtypes and shapes."""
    return [
        {
            "dtype": str(np.asarray(x).dtype),
            "shape": list(np.shape(x)),
            "data": np.asarray(x).ravel().tolist(),
        }
        for x in jax.tree_util.tree_leaves(tree)
    ]


def decode_tree(leaves: list[dict], like):
    """Rebuild a pytree with the structure of ``like`` from :func:`encode_tree` leaves."""
    ref, treedef = jax.tree_util.tree_flatten(like)
    shapes_ok = len(ref) == len(leaves) and all(
        tuple(np.shape(r)) == tuple(leaf["shape"]) for r, leaf in zip(ref, leaves)
    )
    if not shapes_ok:
        raise JaxgranError("cannot resume: the stored optimiser state does not fit this optimiser")
    arrays = [np.asarray(leaf["data"], dtype=leaf["dtype"]).reshape(leaf["shape"]) for leaf in leaves]
    return jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(a) for a in arrays])


def load(path: str) -> dict | None:
    """The stored record of ``path``, or None if there is no such file."""
    if not os.path.exists(path):
        return None
    try:
        if _is_h5(path):
            import h5py

            with h5py.File(path, "r") as f:
                record = json.loads(f.attrs["record"])
        else:
            with open(path) as f:
                record = json.load(f)
    except (OSError, ValueError, KeyError) as e:
        raise JaxgranError(f"cannot read calibration history {path}: {e}") from e
    if record.get("format") != FORMAT:
        raise JaxgranError(f"{path} is not a jaxgran calibration history ({FORMAT})")
    return record


def save(path: str, record: dict) -> None:
    """Write ``record`` to ``path`` atomically (a killed run leaves the previous iterate)."""
    record = {"format": FORMAT, **record}
    tmp = f"{path}.tmp{os.getpid()}"
    if _is_h5(path):
        import h5py

        with h5py.File(tmp, "w") as f:
            f.attrs["record"] = json.dumps(record)
            f["loss"] = np.asarray(record["loss"], float)
            g = f.create_group("params")
            for i, name in enumerate(record["fit"]):
                g[name] = np.asarray([row[i] for row in record["params"]], float)
    else:
        with open(tmp, "w") as f:
            json.dump(record, f)
    os.replace(tmp, path)


def _is_h5(path: str) -> bool:
    return os.fspath(path).lower().endswith((".h5", ".hdf5"))
