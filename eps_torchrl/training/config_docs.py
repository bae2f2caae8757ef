"""The configuration reference page, generated from the recipe schema so it cannot drift.

    python -m eps_torchrl.training.config_docs > docs/configuration.md

Each key's default comes from the dataclass, its description from the comments beside and
above it in ``config.py``, its allowed values from the constants the checks use.
"""

from __future__ import annotations

import inspect
import re
from dataclasses import MISSING, fields, is_dataclass
from typing import Any

from eps_torchrl.training import config as schema
from eps_torchrl.training.loggers import BACKENDS, WANDB_MODES
from eps_torchrl.transforms.reshaped_reward import SPREADS, STEPS
from eps_torchrl.utils.cpu import BF16_MODES

ALLOWED: dict[str, tuple[str, ...]] = {
    "world": schema.WORLDS, "logger.backend": BACKENDS, "logger.mode": WANDB_MODES,
    "sac.updater": schema.SAC_UPDATERS, "sac.bf16": BF16_MODES, "human.kind": schema.HUMAN_KINDS,
    "preferences.selector": schema.SELECTORS, "preferences.model": ("expectation", "bradley_terry"),
    "preferences.normalizer": SPREADS, "preferences.normalizer_steps": STEPS,
    "preferences.bound": schema.BOUND_CHOICES, "preferences.bound_steps": STEPS, "preferences.bf16": BF16_MODES,
    "method": tuple(sorted(schema.SCHEMAS)),
}
RECIPES = (("sac.py", schema.RecipeConfig), ("eps_sac.py, drlhp.py", schema.PreferenceRecipeConfig),
           ("policy_shaping.py", schema.PolicyShapingConfig))


def field_comments(cls: type) -> dict[str, str]:
    """Each field's comment: the ``#`` lines just above it and the one after it on its line."""
    comments, above = {}, []
    for line in inspect.getsource(cls).splitlines()[1:]:
        text = line.strip()
        if text.startswith("#"):
            above.append(text.lstrip("# ").strip())
            continue
        match = re.match(r"(\w+)\s*:[^#]*?(?:#\s*(.*))?$", text)
        if match and not text.startswith(('"""', "def ", "@")):
            comments[match.group(1)] = " ".join([*above, match.group(2) or ""]).strip()
        above = []
    return comments


def default_of(f: Any) -> Any:
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return MISSING


def rows(cls: type, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """``(key, default, allowed, description)`` of every leaf key of ``cls``, nested ones dotted."""
    out, comments = [], field_comments(cls)
    for f in fields(cls):
        kind = getattr(schema, f.type, None) if isinstance(f.type, str) else f.type
        key = prefix + f.name
        if is_dataclass(kind):
            out.extend(rows(kind, key + "."))
            continue
        default = default_of(f)
        shown = "from the recipe's yaml" if default is MISSING or default == "???" else f"`{default!r}`"
        allowed = ", ".join(f"`{v}`" for v in ALLOWED.get(key, ()))
        out.append((key, shown, allowed, comments.get(f.name, "").replace("|", "/")))
    return out


def all_keys() -> set[str]:
    """Every leaf key of every recipe schema (what the page must list)."""
    return {key for _, cls in RECIPES for key, *_ in rows(cls)}


def markdown() -> str:
    """The whole page."""
    lines = ["# Configuration", "",
             "Every key a recipe accepts, with its default, the values the start-up checks allow, and what",
             "it does. Set any of them on the command line (`python recipes/eps_sac.py lam=2 sac.lr=1e-3`);",
             "an unknown key or a value out of range is refused before anything runs, in one line.",
             "This page is generated from the schema (`python -m eps_torchrl.training.config_docs`), and a",
             "test checks that it lists exactly the schema's keys.", ""]
    seen: set[str] = set()
    for recipes, cls in RECIPES:
        new = [r for r in rows(cls) if r[0] not in seen]
        seen.update(r[0] for r in new)
        title = "every recipe" if cls is schema.RecipeConfig else f"{recipes} (besides the ones above)"
        lines += [f"## Keys of {title}", "", "| key | default | allowed | what it does |", "|---|---|---|---|"]
        lines += [f"| `{k}` | {d} | {a} | {c} |" for k, d, a, c in new]
        lines.append("")
    return "\n".join(lines)


if __name__ == "__main__":
    print(markdown(), end="")
