"""How the benchmark scripts print their figures: one row per figure with the
measured value, the target and the ratio measured / target."""

from __future__ import annotations


def print_table(rows: list[tuple[str, str, str, str]]) -> None:
    """Print ``(figure, measured, target, ratio)`` rows as aligned columns."""
    width = max(len(r[0]) for r in rows)
    print(f"{'figure':<{width}}  {'measured':>12}  {'target':>10}  {'ratio':>6}")
    for name, value, target, ratio in rows:
        print(f"{name:<{width}}  {value:>12}  {target:>10}  {ratio:>6}")
