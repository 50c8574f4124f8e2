"""A small, safe formula language over feature-point names.

Rules (measures, proportions, identikit descriptors) are data; their formulas
are parsed here once and evaluated vectorised over many faces. Grammar
(a subset of Python expressions)::

    expr   := number | scalar-call | expr (+ - * /) expr | -expr | (expr)
    point  := "8.3" | "lip_corner_left" | mid(point, point, ...)
    scalar-call := dist(point, point) | dx(point, point) | dy(...) | dz(...)
                 | mean(expr, ...) | abs(expr) | min(expr, ...) | max(expr, ...)

``dx(a, b)`` is ``a.x - b.x`` (signed, millimetres); ``dist`` is Euclidean.
Point names are feature-point ids or names of generic_face/feature_points.toml.
A caller may also allow bare scalar names (``face_length / face_width``): the
identikit rules build ratios over the measures that way.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..base.errors import DataFileError

_POINT_FUNCS = {"mid"}
_PAIR_FUNCS = {"dist", "dx", "dy", "dz"}
_SCALAR_FUNCS = {"mean", "abs", "min", "max"}


@dataclass(frozen=True)
class Formula:
    """A parsed formula: ``evaluate(points)`` maps (n, 84, 3) to (n,)."""

    text: str
    points_used: tuple[str, ...]
    _fn: Callable[[np.ndarray], np.ndarray]

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        """Evaluate on feature-point sets.

        Parameters
        ----------
        points : (84, 3) or (n, 84, 3) float

        Returns
        -------
        float or (n,) float
        """
        p = np.asarray(points, dtype=np.float64)
        single = p.ndim == 2
        out = self._fn(p[None] if single else p)
        out = np.broadcast_to(np.asarray(out, dtype=np.float64), (1 if single else p.shape[0],))
        return float(out[0]) if single else np.array(out)


class FormulaTable:
    """Named formulas in file order, evaluated together (a base for the
    measure and proportion tables: ``entries`` are items with a ``name`` and
    a ``formula``)."""

    @property
    def entries(self) -> tuple:
        raise NotImplementedError

    @property
    def names(self) -> tuple[str, ...]:
        """Names, in order."""
        return tuple(e.name for e in self.entries)

    def __len__(self) -> int:
        return len(self.entries)

    def evaluate(self, points: np.ndarray) -> np.ndarray:
        """Every formula on feature-point sets.

        Parameters
        ----------
        points : (84, 3) or (n, 84, 3) float

        Returns
        -------
        (m,) or (n, m) float
        """
        p = np.asarray(points, dtype=np.float64)
        batch = p if p.ndim == 3 else p[None]
        out = np.stack([e.formula.evaluate(batch) for e in self.entries], axis=1)
        return out if p.ndim == 3 else out[0]


def parse_formula(text: str, index_of: Callable[[str], int], where: str,
                  names: dict[str, Callable[[np.ndarray], np.ndarray]] | None = None) -> Formula:
    """Parse a formula; ``index_of`` maps a point id or name to its row, ``names``
    (optional) bare scalar names to functions of (n, 84, 3) points.

    Raises
    ------
    DataFileError
        Naming ``where`` and the problem.
    """
    if not isinstance(text, str) or not text.strip():
        raise DataFileError(f"{where}: empty formula")
    try:
        tree = ast.parse(text.strip(), mode="eval")
    except SyntaxError:
        raise DataFileError(f"{where}: cannot parse formula {text!r}") from None
    used: list[str] = []

    def point(node) -> Callable[[np.ndarray], np.ndarray]:
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            try:
                row = index_of(node.value)
            except DataFileError:
                raise DataFileError(f"{where}: unknown feature point {node.value!r}") from None
            used.append(node.value)
            return lambda p, r=row: p[:, r, :]
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in _POINT_FUNCS:
            if node.keywords or len(node.args) < 2:
                raise DataFileError(f"{where}: mid() takes two or more points")
            parts = [point(a) for a in node.args]
            return lambda p: sum(f(p) for f in parts) / len(parts)
        raise DataFileError(f"{where}: expected a feature point (a quoted id or name) in {text!r}")

    def scalar(node) -> Callable[[np.ndarray], np.ndarray]:
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float)) and not isinstance(node.value, bool):
            value = float(node.value)
            return lambda p: np.full(p.shape[0], value)
        if isinstance(node, ast.Name):
            if names is None or node.id not in names:
                known = f"; known names: {', '.join(names)}" if names else ""
                raise DataFileError(f"{where}: unknown name {node.id!r} in formula {text!r}{known}")
            used.append(node.id)
            return names[node.id]
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
            inner = scalar(node.operand)
            sign = -1.0 if isinstance(node.op, ast.USub) else 1.0
            return lambda p: sign * inner(p)
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult, ast.Div)):
            a, b = scalar(node.left), scalar(node.right)
            op = node.op
            if isinstance(op, ast.Add):
                return lambda p: a(p) + b(p)
            if isinstance(op, ast.Sub):
                return lambda p: a(p) - b(p)
            if isinstance(op, ast.Mult):
                return lambda p: a(p) * b(p)
            return lambda p: a(p) / b(p)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and not node.keywords:
            name = node.func.id
            if name in _PAIR_FUNCS:
                if len(node.args) != 2:
                    raise DataFileError(f"{where}: {name}() takes two points")
                a, b = point(node.args[0]), point(node.args[1])
                if name == "dist":
                    return lambda p: np.linalg.norm(a(p) - b(p), axis=-1)
                axis = "xyz".index(name[1])
                return lambda p, ax=axis: a(p)[:, ax] - b(p)[:, ax]
            if name in _SCALAR_FUNCS:
                if not node.args or (name == "abs" and len(node.args) != 1):
                    raise DataFileError(f"{where}: wrong number of arguments to {name}()")
                args = [scalar(x) for x in node.args]
                if name == "abs":
                    return lambda p: np.abs(args[0](p))
                reducer = {"mean": np.mean, "min": np.min, "max": np.max}[name]
                return lambda p: reducer(np.stack([f(p) for f in args]), axis=0)
        raise DataFileError(f"{where}: unsupported expression in formula {text!r}")

    fn = scalar(tree.body)
    return Formula(text=text.strip(), points_used=tuple(dict.fromkeys(used)), _fn=fn)
