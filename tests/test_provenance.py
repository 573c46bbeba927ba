"""A figure's provenance: what was measured, stamped when the measurement began."""

from __future__ import annotations

import json
from pathlib import Path

from rtctl.app.provenance import stamp, write_figure


def test_a_figure_keeps_the_stamp_taken_when_its_measurement_began(tmp_path: Path) -> None:
    """A long run's checkout may move under it (a commit, an edit): the figure carries the
    stamp its tool took at the start, not one taken as it is written."""
    began = {
        **stamp(["tool", "--seed", "1"]),
        "commit": "0123456789",
        "date": "2026-01-01 00:00 UTC",
    }
    path = write_figure(tmp_path / "f.json", "tools/x.py", {"n": 1}, started=began)
    figure = json.loads(path.read_text())
    assert figure["provenance"] == json.loads(json.dumps(began))
    assert figure["data"] == {"n": 1} and figure["renderer"] == "tools/x.py"
    now = json.loads(write_figure(tmp_path / "g.json", "tools/x.py", {}, ["tool"]).read_text())
    assert now["provenance"]["command"] == ["tool"]
    assert now["provenance"]["commit"] != "0123456789"
