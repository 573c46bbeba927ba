"""PNG figures of runs, laid out like the paper's Figs. 5–8: reference and output velocity,
the error, true and estimated friction, and the control signals."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rtctl.offline.analyze import plant_rows_at
from rtctl.telemetry import topics
from rtctl.telemetry.mcap_columns import numeric_columns, read_topic_bytes


def _load(path: Path, t_from: float | None, t_to: float | None) -> dict[str, Any]:
    raw = read_topic_bytes(path, (topics.CONTROL, topics.PLANT), t_from, t_to)
    c = numeric_columns(raw[topics.CONTROL], topics.CONTROL_FIELDS)
    p = numeric_columns(raw[topics.PLANT], topics.PLANT_FIELDS)

    def window(cols: dict[str, Any]) -> dict[str, Any]:
        keep = cols["t"] >= (t_from if t_from is not None else -float("inf"))
        keep &= cols["t"] <= (t_to if t_to is not None else float("inf"))
        return {k: v[keep] for k, v in cols.items()}

    return {"control": window(c), "plant": window(p)}


def plot_run(
    path: Path, out_dir: Path, t_from: float | None = None, t_to: float | None = None
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = _load(path, t_from, t_to)
    c, p = data["control"], data["plant"]
    has_plant = p["t"].size > 0
    rows = 4 if has_plant else 3
    fig, axes = plt.subplots(
        rows, 1, figsize=(10, 2.2 * rows), sharex=True, constrained_layout=True
    )
    ax = axes[0]
    ax.plot(c["t"], c["reference"], color="tab:red", lw=1.0, label="reference $v_d$")
    ax.plot(c["t"], c["velocity"], color="tab:blue", lw=0.8, label="output ω (measured)")
    if has_plant:
        ax.plot(p["t"], p["velocity"], color="k", lw=0.8, label="output ω (true)")
    ax.set_ylabel("velocity, rad/s")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    ax.plot(c["t"], c["error"], color="tab:blue", lw=0.8, label="measured")
    if has_plant:
        at = plant_rows_at(p["t"], c["t"])
        ax.plot(c["t"], c["reference"] - p["velocity"][at], color="k", lw=0.8, label="true")
        ax.legend(loc="upper right", fontsize=8)
    ax.set_ylabel("error, rad/s")
    ax.axhline(0.0, color="0.6", lw=0.5)
    if has_plant:
        ax = axes[2]
        ax.plot(p["t"], p["friction"], color="tab:red", lw=1.0, label="true friction")
        ax.plot(c["t"], c["u_comp"], color="tab:blue", lw=0.8, label="estimated (observer)")
        ax.set_ylabel("friction")
        ax.legend(loc="upper right", fontsize=8)
    ax = axes[-1]
    ax.plot(c["t"], c["u_pi"], color="tab:blue", lw=0.8, label="PI command $u_{PI}$")
    ax.plot(c["t"], c["u"], color="tab:red", lw=0.8, label="total command u")
    ax.set_ylabel("command")
    ax.set_xlabel("t, s")
    ax.legend(loc="upper right", fontsize=8)
    fig.suptitle(path.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{path.stem}.png"
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target


def plot_comparison(
    paths: list[Path],
    results: list[dict[str, Any]],
    out_dir: Path,
    t_from: float | None = None,
    t_to: float | None = None,
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bar) = plt.subplots(2, 1, figsize=(10, 6), constrained_layout=True)
    for path in paths:
        c = _load(path, t_from, t_to)["control"]
        ax.plot(c["t"], c["error"], lw=0.7, label=path.stem)
    ax.set_ylabel("error, rad/s")
    ax.set_xlabel("t, s")
    ax.legend(loc="upper right", fontsize=8)
    names = [p.stem for p in paths]
    mse = [r.get("true_tracking", r["tracking"])["overall"]["mse"] for r in results]
    bar.bar(names, mse, color="tab:blue")
    bar.set_yscale("log")
    bar.set_ylabel("mse against the true velocity (measured on a rig), (rad/s)²")
    bar.tick_params(axis="x", labelrotation=20)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / "comparison.png"
    fig.savefig(target, dpi=110)
    plt.close(fig)
    return target
