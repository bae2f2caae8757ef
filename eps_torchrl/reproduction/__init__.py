"""The appendix's reproduction: the grid of runs (resumable, local or on Ray) and its report."""

from eps_torchrl.reproduction.grid import (
    LAMS,
    METHODS,
    Run,
    execute,
    plan,
    ready_in_order,
    run_local,
    run_on_ray,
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

__all__ = ["LAMS", "METHODS", "Run", "execute", "figures", "markdown", "plan", "ready_in_order", "run_local",
           "run_on_ray", "spearman", "summarise", "with_curve_return", "with_pit_clearance",
           "with_reference_explicability"]
