"""Training curves from a checkpoint's history (loss and validation MPJPE against steps) as a PNG."""

from __future__ import annotations

from pathlib import Path

import torch

__all__ = ["plot_training_curves"]


def plot_training_curves(checkpoint: str | Path, out_png: str | Path) -> Path:
    """Plot training loss [mm] and validation MPJPE [mm] per horizon against steps; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from unimask.metrics import HORIZONS_MS
    from unimask.online import resolve_checkpoint

    path = resolve_checkpoint(checkpoint)
    state = torch.load(path, map_location="cpu", weights_only=True)
    # An ensemble: each member's run, member 0 solid, member 1 dashed, ...
    histories = [m["history"] for m in state["member_info"]] if "member_info" in state else [state["history"]]
    fig, (ax_loss, ax_val) = plt.subplots(1, 2, figsize=(10, 3.8))
    for member, (history, style) in enumerate(zip(histories, ("-", "--", ":", "-."))):
        tag = f" (member {member})" if len(histories) > 1 else ""
        ax_loss.plot(history["step"], history["loss_mm"], lw=0.8, ls=style, label=f"loss{tag}")
        val = list(zip(*history["val_mpjpe_mm"])) if history["val_mpjpe_mm"] else []
        for horizon, series, color in zip(HORIZONS_MS, val, plt.rcParams["axes.prop_cycle"].by_key()["color"]):
            label = f"{horizon} ms" if member == 0 else None
            ax_val.plot(history["val_step"], series, marker="o", ms=3, ls=style, color=color, label=label)
    ax_loss.set(xlabel="step", ylabel="training loss [mm]", title="training loss (MPJPE, weighted as configured)")
    if len(histories) > 1:
        ax_loss.legend(fontsize=7)
    ax_val.set(xlabel="step", ylabel="validation MPJPE [mm]", title="S11 forecast")
    ax_val.legend(fontsize=7, ncol=2)
    fig.suptitle(f"{path.parent.name}/{path.stem}")
    fig.tight_layout()
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(out)
    return out
