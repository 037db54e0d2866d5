"""Where one iteration of the handover's arm IK goes (issue 17: the IK is what is left of a control step once
the predictor is fast): median time of each part of one ``sim.ik.solve_on_dofs`` call, taken from the
default handover scenario mid-reach (oracle predictor, seed 0, after 60 control steps).

    OMP_NUM_THREADS=1 python docs/tools/ik_breakdown.py

Parts: mink's QP build (``mink.build_ik``: each task's objective, each limit's inequalities, the stacking),
the reduction to the arm's degrees of freedom with the daqp solve, and the configuration update that
integrates the step.
"""

from __future__ import annotations

import argparse
import time

import mink
import numpy as np
import qpsolvers

from sim.ik import IK_DT, IK_SOLVER, solve_on_dofs
from sim.scenario import build_task, load_scenario


def median_ms(call, repeats: int) -> float:
    for _ in range(10):
        call()
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        call()
        samples.append(time.perf_counter() - start)
    return 1e3 * float(np.median(samples))


def breakdown(steps: int = 60, repeats: int = 300) -> dict[str, float]:
    scenario, _ = load_scenario("scenarios/handover.toml", {"predictor.name": "oracle"})
    task = build_task(scenario, 0)
    for _ in range(steps):
        task.step()
    arm = task.arm
    config, tasks, limits, dofs = arm.configuration, arm.tasks, arm.limits, arm.arm_dofs
    q = config.q.copy()
    problem = mink.build_ik(config, tasks, IK_DT, arm.damping, limits)
    reduced = qpsolvers.Problem(problem.P[np.ix_(dofs, dofs)], problem.q[dofs], problem.G[:, dofs], problem.h)
    parts = {"one iteration (solve_on_dofs)": lambda: solve_on_dofs(config, tasks, limits, arm.damping, dofs),
             "mink.build_ik": lambda: mink.build_ik(config, tasks, IK_DT, arm.damping, limits)}
    for item in tasks:
        parts[f"  task {type(item).__name__}"] = lambda item=item: item.compute_qp_objective(config)
    for k, item in enumerate(limits):
        parts[f"  limit {k} {type(item).__name__}"] = lambda item=item: item.compute_qp_inequalities(config, IK_DT)
    parts["daqp solve (reduced QP)"] = lambda: qpsolvers.solve_problem(reduced, solver=IK_SOLVER)
    parts["configuration update"] = lambda: config.update(q)
    return {name: round(median_ms(call, repeats), 4) for name, call in parts.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=300)
    args = parser.parse_args()
    for name, ms in breakdown(repeats=args.repeats).items():
        print(f"{name:40s} {ms:8.4f} ms")


if __name__ == "__main__":
    main()
