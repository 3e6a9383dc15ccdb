"""The record of one closed-loop run: arrays indexed by step, written as ``log.npz`` + ``log.json``."""

from __future__ import annotations

import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments import provenance

#: The arrays of ``log.npz``, one entry per step (the first axis), in the order they are recorded. ``s`` and ``z``
#: are the truth; ``s_meas`` the measured features (noise included; NaN where a point is not seen) and
#: ``theta_meas`` the pan encoder's reading, what the robot itself had (``visloss export`` writes them).
LOG_KEYS = ("t", "pose", "theta", "s", "z", "s_est", "z_est", "visible", "failure", "mu_coll", "mu_occ", "d_coll",
            "alpha", "d_occ", "clearance", "q_cmd", "q_unsat", "q_applied", "q_measured", "saturated", "pan_guarded",
            "feature_error_px", "s_meas", "theta_meas")


@dataclass
class RunLog:
    """Arrays indexed by step (first axis, :data:`LOG_KEYS`), plus the run's identity."""

    scenario: str
    estimator: str
    seed: int
    arrays: dict[str, np.ndarray]
    timing: dict[str, float]
    aborted: str | None = None  # why the run stopped early without success, if it did

    def __getitem__(self, key: str) -> np.ndarray:
        return self.arrays[key]

    @property
    def steps(self) -> int:
        return int(self.arrays["t"].size)

    def save(self, path: Path, config: dict | None = None) -> Path:
        """``.npz`` of the arrays, with the configuration and seed as strict JSON beside it (``.json``)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, **self.arrays)
        meta = {"scenario": self.scenario, "estimator": self.estimator, "seed": self.seed,
                "timing": self.timing, "aborted": self.aborted, "config": config or {}}
        provenance.write_json(path.with_suffix(".json"), meta)
        return path

    @classmethod
    def load(cls, path: Path) -> "RunLog":
        """The log at ``path`` (``.npz`` + ``.json``). A damaged or foreign file (truncated, empty, a flipped
        byte, not a zip, missing fields) raises ``ValueError`` naming the file; a missing one ``OSError``."""
        path = Path(path)
        where = path.with_suffix(".json")
        try:
            meta = provenance.read_json(where, strict=False)  # logs of older versions too
            where = path
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
            where = path.with_suffix(".json")
            return cls(meta["scenario"], meta["estimator"], meta["seed"], arrays, meta["timing"], meta.get("aborted"))
        except FileNotFoundError:
            raise
        except (ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            # numpy reports damage as any of these, depending on which byte is wrong
            reason = f"missing field {exc}" if isinstance(exc, KeyError) else (str(exc).splitlines() or [""])[0]
            raise ValueError(f"{where}: damaged or not a visloss log ({type(exc).__name__}: {reason})") from None
