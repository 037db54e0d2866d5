"""Offscreen rendering beside a CUDA build of torch (issue 33): a fresh process renders as the package does,
then trains a step as ``unimask train`` does (AdamW imports torch's compiler machinery, and with it triton on
a CUDA build). With the CUDA build and a renderer made before triton was imported, the process died of a
segmentation fault here; with the CPU build (no triton) it checks the same order."""

from __future__ import annotations

import subprocess
import sys

ORDER = """
import mujoco, torch
from sim.offscreen import renderer
model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
r = renderer(model, 16, 16); r.update_scene(mujoco.MjData(model)); frame = r.render(); r.close()
p = torch.zeros(3, requires_grad=True)
opt = torch.optim.AdamW([p]); p.sum().backward(); opt.step()
import torch._dynamo
print("ok", frame.shape)
"""


def test_rendering_then_training_in_one_process_does_not_crash(offscreen_gl):
    done = subprocess.run([sys.executable, "-c", ORDER], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, f"exit {done.returncode} (-11 or 139: the segfault); stderr: {done.stderr[-2000:]}"
    assert done.stdout.strip() == "ok (16, 16, 3)"
