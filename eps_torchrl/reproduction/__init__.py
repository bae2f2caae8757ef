"""The appendix's reproduction: the grid of runs (resumable, local or on Ray) and its report."""

from eps_torchrl.reproduction.clock import GridClock
from eps_torchrl.reproduction.grid import (
    LAMS,
    METHODS,
    Run,
    Task,
    execute,
    execute_task,
    plan,
    ready_in_order,
    run_local,
    run_on_ray,
    tasks,
)
from eps_torchrl.reproduction.report import (
    figures,
    markdown,
    spearman,
    summarise,
    with_curve_return,
    with_pit_clearance,
    with_reference_explicability,
)

__all__ = ["LAMS", "METHODS", "GridClock", "Run", "Task", "execute", "execute_task", "figures", "markdown",
           "plan", "ready_in_order", "run_local", "run_on_ray", "spearman", "summarise", "tasks",
           "with_curve_return", "with_pit_clearance", "with_reference_explicability"]
