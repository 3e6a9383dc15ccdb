"""Pages generated at build time (mkdocs-gen-files), so that they cannot drift from the code or the results.

- ``reference/scenario.md`` from the scenario schema (:mod:`experiments.sim.schema`);
- ``reference/cli.md`` from the command line's parser (:func:`experiments.cli.build_parser`);
- ``plugin-example.md`` from the files of ``examples/visloss-midpoint``;
- ``results.md`` from a ``visloss compare`` folder and a ``visloss study ablation`` folder: those named by
  ``VISLOSS_DOCS_RESULTS`` and ``VISLOSS_DOCS_ABLATION``, or the default compare and the ablation study
  run here into a temporary folder;
- ``changelog.md``, a copy of ``CHANGELOG.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import mkdocs_gen_files

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from experiments import cli  # noqa: E402
from experiments.sim import schema  # noqa: E402


def write(name: str, text: str) -> None:
    with mkdocs_gen_files.open(name, "w") as fh:
        fh.write(text)


def cli_reference() -> str:
    parser = cli.build_parser()
    lines = ["# Command line", "", "Generated from the parser (`experiments/cli.py`). Every command ends an expected",
             "failure with one line, `visloss: error: ...`, and exit code 2; Ctrl-C with one line and 130;",
             "`--debug` (or `VISLOSS_DEBUG=1`) shows the traceback.", "", "```text", parser.format_usage().strip(), "```", ""]
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    helps = {a.dest: a.help for a in sub._choices_actions}
    for name, p in sub.choices.items():
        lines += [f"## `visloss {name}`", "", helps.get(name) or "", "", "```text", p.format_usage().strip(), "```", ""]
        rows = [a for a in p._actions if not isinstance(a, argparse._HelpAction)]
        if rows:
            lines += ["| argument | meaning | default |", "|---|---|---|"]
            for a in rows:
                names = ", ".join(f"`{s}`" for s in a.option_strings) or f"`{a.metavar or a.dest}`"
                choices = f" (one of {', '.join(map(str, a.choices))})" if a.choices else ""
                default = "" if a.default in (None, False, argparse.SUPPRESS) else f"`{a.default}`"
                lines.append(f"| {names} | {(a.help or '').replace('|', '/')}{choices} | {default} |")
            lines.append("")
    return "\n".join(lines)


def plugin_page() -> str:
    ex = ROOT / "examples" / "visloss-midpoint"
    lines = ["# A complete plugin: `examples/visloss-midpoint`", "",
             "A second-order estimator (the explicit midpoint rule on eq. (5)) as a package of its own. Install it",
             "beside visloss and it is registered through its entry point; nothing in visloss changes:", "",
             "```bash", "pip install -e examples/visloss-midpoint", "visloss estimators            # ... midpoint   order=2   batched",
             "visloss run paper-sim --estimator midpoint", "python -m pytest tests/estimators/test_estimator_contract.py -k midpoint   # the shared suite",
             "```", "", "visloss's tests do exactly this (`tests/estimators/test_plugin_example.py`). The files, as they are:", ""]
    for rel, lang in (("pyproject.toml", "toml"), ("visloss_midpoint/__init__.py", "python")):
        lines += [f"## `{rel}`", "", f"```{lang}", (ex / rel).read_text().rstrip(), "```", ""]
    return "\n".join(lines)


def _folder(env: str, argv: list[str], tmp: Path) -> Path:
    if os.environ.get(env):
        given = Path(os.environ[env])
        if not given.is_dir():
            raise SystemExit(f"{env}={given}: no such folder (unset it to run the command here)")
        return given
    out = tmp / argv[0]
    subprocess.run([sys.executable, "-m", "experiments.cli", *argv, "--out", str(out), "--no-progress"], cwd=ROOT,
                   check=True, stdout=subprocess.DEVNULL)
    return out


def _fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def _table(rows: list[dict], keys: list[str]) -> list[str]:
    return ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)] + \
           ["| " + " | ".join(_fmt(r.get(k)) for k in keys) + " |" for r in rows]


def results_page(compare: Path, ablation: Path) -> str:
    rows = json.loads((compare / "summary.json").read_text())
    manifest = json.loads((compare / "manifest.json").read_text())
    lines = ["# Results", "", f"Generated from `{' '.join(manifest.get('command', ['visloss', 'compare']))}` "
             f"(visloss {manifest.get('versions', {}).get('visloss', '?')}, commit "
             f"{str(manifest.get('git', {}).get('commit', '?'))[:10]}), not copied by hand. Errors are over the loss "
             "windows; `us_per_step` is the estimator's time per step on the machine that built these docs.", ""]
    keys = ["estimator", "max_s_error_px", "rms_s_error_px", "drift_px_per_s", "us_per_step", "success",
            "min_clearance_m", "omega_flips", "varpi_flips"]
    for sc in dict.fromkeys(r["scenario"] for r in rows):
        lines += [f"## {sc}", ""] + _table([r for r in rows if r["scenario"] == sc], keys) + [""]
        for stem in (f"errors_{sc}", f"trajectories_{sc}"):
            if (compare / f"{stem}.png").is_file():
                with mkdocs_gen_files.open(f"img/{stem}.png", "wb") as fh:
                    fh.write((compare / f"{stem}.png").read_bytes())
                lines += [f"![{stem}](img/{stem}.png)", ""]
    ab = json.loads((ablation / "ablation.json").read_text())["rows"]
    lines += ["## Ablations (`visloss study ablation`)", ""] + _table(
        ab, ["scenario", "variant", "success", "collided", "steps", "min_clearance_m", "aborted"]) + [""]
    if (ablation / "ablation.png").is_file():
        with mkdocs_gen_files.open("img/ablation.png", "wb") as fh:
            fh.write((ablation / "ablation.png").read_bytes())
        lines += ["![ablation](img/ablation.png)", ""]
    return "\n".join(lines)


write("reference/scenario.md", schema.markdown())
write("reference/cli.md", cli_reference())
write("plugin-example.md", plugin_page())
write("changelog.md", (ROOT / "CHANGELOG.md").read_text())
with tempfile.TemporaryDirectory() as tmp:
    # the full comparison (not --quick: cut at 600 steps, no run would reach its goal)
    write("results.md", results_page(_folder("VISLOSS_DOCS_RESULTS", ["compare"], Path(tmp)),
                                     _folder("VISLOSS_DOCS_ABLATION", ["study", "ablation"], Path(tmp))))
