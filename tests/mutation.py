"""Mutation testing: run mutmut over the groups of ``tests/mutation.toml`` and check their kill rates.

Usage (from the repository root, in the venv that has the ``test`` extra)::

    python tests/mutation.py                 # every group
    python tests/mutation.py compare sweep   # some groups
    python tests/mutation.py --ci            # the reduced set that .ci/run runs
    python tests/mutation.py --list risk     # also print each survivor's diff

Each group runs mutmut in a scratch copy of the tree (the files git knows, committed or not), with a
``[tool.mutmut]`` section written for that group alone, so groups never share mutmut's cache and the
working tree is never touched. A mutant counts as killed when a test failed or timed out; one that no
test reaches counts as a survivor. Writes ``results/mutation/<group>.json`` (every mutant and its
status) and exits 1 if any group's kill rate is below the threshold.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CONFIG = Path(__file__).with_name("mutation.toml")
PACKAGES = ("control", "estimators", "robot", "experiments")
KILLED = {"killed", "timeout"}


def tracked_files(root: Path) -> list[str]:
    """Files git tracks or would track (untracked but not ignored): what a clean checkout plus the change has."""
    try:
        out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=root,
                             capture_output=True, text=True, check=True).stdout
        return [f for f in out.splitlines() if (root / f).is_file()]
    except (OSError, subprocess.CalledProcessError):
        return [str(p.relative_to(root)) for d in (*PACKAGES, "tests") for p in (root / d).rglob("*")
                if p.is_file() and "__pycache__" not in p.parts] + ["pyproject.toml"]


def toml_list(values) -> str:
    return "[" + ", ".join(json.dumps(v) for v in values) + "]"


def prepare(group: str, spec: dict, config: dict, work: Path) -> None:
    """Copy the tree into ``work`` and give its pyproject a ``[tool.mutmut]`` section for ``group``."""
    for rel in tracked_files(ROOT):
        if rel.startswith(("mutants/", "results/")):
            continue
        dest = work / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dest)
    tests = [t for t in spec["tests"] if (work / t).is_file()]
    if not tests:
        raise SystemExit(f"mutation: group {group!r} has none of its test files: {spec['tests']}")
    section = "\n".join([
        "", "[tool.mutmut]",
        f"source_paths = {toml_list(PACKAGES)}",
        f"only_mutate = {toml_list(spec['files'])}",
        f"pytest_add_cli_args_test_selection = {toml_list(tests)}",
        # slow studies would catch a mutant by a changed path, not by a check: they never run here, but a
        # slow test that checks one rule does (marked mutants, tests/conftest.py)
        f"pytest_add_cli_args = {toml_list(['-m', 'not slow or mutants', '-p', 'no:cacheprovider'])}",
        f"do_not_mutate_patterns = {toml_list(config.get('do_not_mutate_patterns', []))}",
        "",
    ])
    with open(work / "pyproject.toml", "a") as fh:
        fh.write(section)


def parse_results(text: str) -> dict[str, str]:
    """``mutmut results --all true`` lines ``    name: status`` as a dict."""
    out = {}
    for line in text.splitlines():
        m = re.match(r"^\s+(\S+): (.+)$", line)
        if m:
            out[m.group(1)] = m.group(2).strip()
    return out


def selected(name: str, patterns: list[str] | None) -> bool:
    if not patterns:
        return True
    import fnmatch

    return any(fnmatch.fnmatchcase(name, p) for p in patterns)


def run_group(group: str, spec: dict, config: dict, show: bool, keep: bool) -> dict:
    work = Path(tempfile.mkdtemp(prefix=f"visloss-mutation-{group}-"))
    try:
        prepare(group, spec, config, work)
        env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
        env.pop("PYTHONPATH", None)
        t0 = time.perf_counter()
        cmd = [sys.executable, "-m", "mutmut", "run", *spec.get("functions", [])]
        proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True)
        elapsed = time.perf_counter() - t0
        res = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work, env=env,
                             capture_output=True, text=True)
        status = {k: v for k, v in parse_results(res.stdout).items() if selected(k, spec.get("functions"))}
        if proc.returncode != 0 or not status:
            sys.stderr.write(proc.stdout[-4000:] + proc.stderr[-4000:])
            raise SystemExit(f"mutation: mutmut failed for group {group!r} (exit {proc.returncode})")
        survivors = sorted(k for k, v in status.items() if v not in KILLED)
        diffs = {}
        if show:
            for name in survivors:
                diff = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work, env=env,
                                      capture_output=True, text=True).stdout
                diffs[name] = "\n".join(line for line in diff.splitlines() if line[:1] in "+-" and line[:3] not in ("+++", "---"))
        killed = sum(v in KILLED for v in status.values())
        return {"group": group, "mutants": len(status), "killed": killed, "rate": killed / len(status),
                "seconds": round(elapsed, 1), "survivors": {k: status[k] for k in survivors}, "diffs": diffs,
                "status": status}
    finally:
        if keep:
            print(f"  kept {work}")
        else:
            shutil.rmtree(work, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    config = tomllib.loads(CONFIG.read_text())
    groups = config["groups"]
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("groups", nargs="*", help=f"groups to run (default: all): {', '.join(groups)}")
    parser.add_argument("--ci", action="store_true", help=f"the reduced set .ci/run runs: {', '.join(config['ci'])}")
    parser.add_argument("--list", action="store_true", help="print each survivor's diff")
    parser.add_argument("--keep", action="store_true", help="keep the scratch copies (to inspect with mutmut)")
    parser.add_argument("--out", default=str(ROOT / "results" / "mutation"), help="where the JSON results go")
    args = parser.parse_args(argv)
    names = args.groups or (config["ci"] if args.ci else list(groups))
    unknown = [g for g in names if g not in groups]
    if unknown:
        parser.error(f"unknown group(s) {unknown}; known: {', '.join(groups)}")
    threshold = float(config["threshold"])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for name in names:
        print(f"mutation: {name} ...", flush=True)
        r = run_group(name, groups[name], config, args.list, args.keep)
        (out / f"{name}.json").write_text(json.dumps(r, indent=2, ensure_ascii=False))
        results.append(r)
        print(f"  {r['killed']}/{r['mutants']} killed ({100 * r['rate']:.1f} %) in {r['seconds']} s", flush=True)
        for k, v in r["survivors"].items():
            print(f"    {v}: {k}")
            if k in r["diffs"]:
                print("      " + r["diffs"][k].replace("\n", "\n      "))
    print(f"\n{'group':<12} {'mutants':>8} {'killed':>8} {'rate':>7}")
    for r in results:
        flag = "" if r["rate"] >= threshold else f"  < {100 * threshold:.0f} %"
        print(f"{r['group']:<12} {r['mutants']:>8} {r['killed']:>8} {100 * r['rate']:>6.1f}%{flag}")
    return 0 if all(r["rate"] >= threshold for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
