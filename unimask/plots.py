"""Training curves from a checkpoint's history (loss and validation MPJPE against steps) as a PNG."""

from __future__ import annotations

from pathlib import Path

from unimask.checkpoints import CheckpointError, read_checkpoint
from unimask.fileio import atomic_write

__all__ = ["plot_training_curves"]

_HISTORY_KEYS = {"step", "loss_mm", "val_step", "val_mpjpe_mm"}


def plot_training_curves(checkpoint: str | Path, out_png: str | Path) -> Path:
    """Plot training loss [mm] and validation MPJPE [mm] per horizon against steps; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from unimask.metrics import HORIZONS_MS

    path, state = read_checkpoint(checkpoint)
    # An ensemble: each member's run, member 0 solid, member 1 dashed, ...
    histories = [m.get("history") for m in state["member_info"]] if "member_info" in state else [state.get("history")]
    if not all(isinstance(h, dict) and _HISTORY_KEYS <= set(h) for h in histories):
        raise CheckpointError(f"{path}: checkpoint lacks a training 'history' with {', '.join(sorted(_HISTORY_KEYS))}; "
                              "expected a file written by `unimask train`")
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
    try:
        return atomic_write(out_png, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    finally:
        plt.close(fig)
