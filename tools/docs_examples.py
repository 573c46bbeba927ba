"""Run the command lines the docs show as examples and keep what they printed, so an example's
output in the docs is what the command printed at a known commit, not typed by hand.

Each example is a list of command lines run in order in a scratch folder (`{tmp}` in a line is
that folder); the figure is the commands and their output, as a terminal shows them.

    python tools/docs_examples.py [NAME ...] [--json-dir docs/data]

writes docs/data/example-NAME.json for each example (all of them by default), for
tools/render_docs.py.
"""

from __future__ import annotations

import argparse
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
SIMULATED_RIG = "--config config/rig.yaml --set backend=sim --set can.interface=virtual"

EXAMPLES: dict[str, list[str]] = {
    "check-rig-simulated": [f"rtctl check {SIMULATED_RIG}"],
    "check-backwards-encoder": ["rtctl check --set sim.wiring.encoder_sign=-1"],
    "check-cia402": ["rtctl check --set protocol=cia402"],
    "check-cia402-vendor-eds": [
        "rtctl check --set protocol=cia402 --set cia402.eds=tests/data/eds/yiyou-EuServo-V1.4.eds "
        "--set cia402.rated_torque_mnm=1000"
    ],
    "check-cia402-no-cst": [
        "rtctl check --set protocol=cia402 --set cia402.eds=tests/data/eds/schunk-PRL120.eds"
    ],
    "check-cia402-emcy": [
        "rtctl check --set protocol=cia402 --set sim.cia402.faults.emcy_at_s=0.3"
    ],
    "schedule-segments": [
        'rtctl run --duration 20 --set "schedule=[{t: 10.0, set: {observer.kind: none}}]" '
        "--out {tmp}/ab.mcap --control off",
        "rtctl analyze {tmp}/ab.mcap",
    ],
}


def run_example(lines: list[str], tmp: Path) -> list[dict[str, Any]]:
    shown = []
    for line in lines:
        argv = shlex.split(line.replace("{tmp}", str(tmp)))
        assert argv[0] == "rtctl", line
        done = subprocess.run(
            [sys.executable, "-m", "rtctl", *argv[1:]],
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=600,
        )
        output = (done.stdout + done.stderr).replace(str(tmp), "runs")
        command = line.replace("{tmp}", "runs")
        shown.append({"command": command, "output": output, "code": done.returncode})
    return shown


def render(data: dict[str, Any]) -> str:
    """The example as a terminal shows it (tools/render_docs.py)."""
    text = []
    for step in data["steps"]:
        text.append(f"$ {step['command']}")
        text.extend(line.rstrip() for line in step["output"].rstrip().splitlines())
    return "```\n" + "\n".join(text) + "\n```"


def main() -> None:
    from rtctl.app.provenance import write_figure

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", choices=[*EXAMPLES, []], metavar="NAME")
    parser.add_argument("--json-dir", type=Path, default=ROOT / "docs" / "data")
    args = parser.parse_args()
    for name in args.names or EXAMPLES:
        with tempfile.TemporaryDirectory() as tmp:
            steps = run_example(EXAMPLES[name], Path(tmp))
        argv = ["python", "tools/docs_examples.py", name]
        path = write_figure(
            args.json_dir / f"example-{name}.json", "tools/docs_examples.py", {"steps": steps}, argv
        )
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
