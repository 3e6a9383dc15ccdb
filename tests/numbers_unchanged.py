"""Every number unchanged: record closed-loop logs and compare them bit for bit after a refactoring.

    python tests/numbers_unchanged.py record DIR    # before: writes DIR/<case>.npz
    python tests/numbers_unchanged.py check DIR     # after: np.array_equal on every array, exit 1 if any differs

The cases: both built-in scenarios (exp-like has feature noise, encoder noise and delay, a jittered
period and the hand occlusion) and the layouts of ``tests/layouts/``, with each family of estimator
(closed form, Runge-Kutta, the Kalman filters, the baseline), plus the image pipeline and a calibration
error. A script, not a test: its files hold the numbers of one machine's libraries.
"""

from __future__ import annotations

import sys
from pathlib import Path

# run as a script, its folder would come first on the path, and tests/experiments would hide the package
sys.path[0] = str(Path(__file__).resolve().parent.parent)

import numpy as np  # noqa: E402

from experiments.sim import closed_loop, overrides, scenario as scenarios  # noqa: E402

LAYOUTS = Path(__file__).parent / "layouts"
CASES = [(sc, est, ()) for sc in ("paper-sim", "exp-like")
         for est in ("exact", "euler", "rk4", "ekf", "ukf", "hold-last", "abm4")]
CASES += [(str(p), "exact", ()) for p in sorted(LAYOUTS.glob("*.toml"))]
CASES += [("paper-sim", "exact", ("measurement=image", "max_steps=150")),
          ("exp-like", "rk4", ("calibration.Dx=0.02", "calibration.f=0.03", "depth=ekf", "depth_guess=2.0"))]


def _cases():
    for where, est, sets in CASES:
        sc = overrides.apply(scenarios.load(where).source, list(sets)) if sets else scenarios.load(where)
        key = "_".join([Path(where).stem, est, *[s.replace("=", "-") for s in sets]])
        yield key, sc, est


def _equal(a: np.ndarray, b: np.ndarray) -> bool:
    nan = a.dtype.kind in "fc" and b.dtype.kind in "fc"
    return np.array_equal(a, b, equal_nan=nan)


def main(argv: list[str]) -> int:
    mode, out = argv[0], Path(argv[1])
    out.mkdir(parents=True, exist_ok=True)
    bad = 0
    for key, sc, est in _cases():
        log = closed_loop.run(sc, est)
        arrays = {k: np.asarray(v) for k, v in log.arrays.items()}
        arrays["aborted"] = np.asarray(str(log.aborted))
        path = out / f"{key}.npz"
        if mode == "record":
            np.savez(path, **arrays)
            print(f"recorded {key}: {arrays['t'].size} steps")
            continue
        with np.load(path) as ref:
            diff = sorted(set(ref.files) ^ set(arrays)) + [k for k in ref.files if k in arrays
                                                            and not _equal(ref[k], arrays[k])]
        bad += bool(diff)
        print(f"{'DIFFERS' if diff else 'same   '} {key}: {arrays['t'].size} steps {' '.join(diff)}")
    return int(bad > 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
