"""`rtctl identify --report DIR`: every figure of an identification as JSON, and the static
curve against the staircase's levels, each direction's fit and the breakaway commands."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

from rtctl.app.identify import Identified
from rtctl.offline import identify_fit as fit


def report(result: Identified, folder: Path) -> list[Path]:
    """Figures and a JSON of every figure into `folder`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    data = {
        "model": result.model,
        "static": result.static.as_dict(),
        "per_direction": {k: v.as_dict() for k, v in result.per_direction.items()},
        "breakaway": result.breakaway,
        "presliding": dataclasses.asdict(result.presliding),
        "written": result.written,
        "notes": result.notes,
        "uncertain": result.uncertain,
        "not_determined": list(result.undetermined),
        "experiments": result.experiments,
        "levels": [dataclasses.asdict(lv) for lv in result.levels],
        "rig_seconds": result.rig_seconds,
        "wall_seconds": result.wall_seconds,
    }
    path = folder / "identify.json"
    path.write_text(json.dumps(data, indent=2, default=float) + "\n")
    written.append(path)
    s = result.static
    v = np.geomspace(1e-4, 2.0, 300)
    fig, ax = plt.subplots(figsize=(7, 4))
    p = np.array([s.fc, s.fs, s.vs, s.sigma2])
    ax.semilogx(v, fit.static_curve(p, v, s.exponent), "k", label="fit")
    for sign, marker in ((1.0, "o"), (-1.0, "s")):
        pts = [lv for lv in result.levels if lv.target * sign > 0 and lv.velocity != 0.0]
        ax.semilogx(
            [abs(lv.velocity) for lv in pts],
            [abs(lv.command - result.damping_per_gain * lv.velocity) for lv in pts],
            marker,
            ms=4,
            mfc="none",
            label="levels, " + ("positive" if sign > 0 else "negative"),
        )
    for name, d in result.per_direction.items():
        q = np.array([d.fc, d.fs, d.vs, d.sigma2])
        ax.semilogx(v, fit.static_curve(q, v, d.exponent), "--", lw=0.8, label=f"fit, {name} only")
    for name, u in result.breakaway.items():
        if math.isfinite(u):
            ax.axhline(abs(u), color="tab:red", lw=0.6, ls=":", label=f"{name} at |u| {abs(u):.3g}")
    ax.set_xlabel("|velocity|, rad/s")
    ax.set_ylabel("friction, command units")
    ax.set_title(f"static curve: Fc {s.fc:.4g}, Fs {s.fs:.4g}, vs {s.vs:.3g}, σ2 {s.sigma2:.3g}")
    ax.legend(fontsize=7)
    fig.tight_layout()
    figure = folder / "static-curve.png"
    fig.savefig(figure, dpi=110)
    plt.close(fig)
    written.append(figure)
    return written
