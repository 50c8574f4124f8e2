"""Animating from feature-point trajectories (motion capture of FDPs).

A trajectory file gives, per frame, the 3D positions of some MPEG-4 feature
points of a performer (e.g. 60 fps motion data). Each frame's displacements
from the performer's neutral are carried to the target face scaled by the
ratio of the two faces' FAPUs (lower face: mouth width across, mouth-nose
separation up and forward; upper face: eye separation and eye-nose
separation), as Fratarcangeli et al. copy facial motion. The rig then
reproduces them: the jaw angle from the chin (2.1), the eyelids from the
lid points, and the bounded actuator activations from the rest, by bounded
least squares.

The file (read and written by :mod:`studio.formats.trajectory_file`)::

    {"format": "face-studio-trajectory", "format_version": 1, "units": "mm",
     "fps": 60, "points": ["2.1", "8.3", ...],
     "neutral": [[x, y, z], ...],          # optional: default frame 0
     "frames": [[[x, y, z], ...], ...]}     # one position per listed point
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..base.errors import StudioError
from ..generic.fapu import compute_fapu
from .bounded import bounded_lstsq
from .faps import POINT_RIDGE, FapAnimator, _fdp_basis
from .rig import RigState

LOWER_GROUPS = (2, 6, 8)
JOINT_POINTS = ("2.1", "3.1", "3.2", "3.3", "3.4")
#: Alternations of the joint estimate and the muscle solve per frame.
JOINT_ITERATIONS = 3


@dataclass
class Trajectory:
    """Feature-point motion of a performer."""

    fps: float
    points: tuple[str, ...]
    neutral: np.ndarray  #: (p, 3)
    frames: np.ndarray  #: (n, p, 3)

    def __len__(self) -> int:
        return len(self.frames)


class TrajectorySolver:
    """Rig states that reproduce a trajectory on one face."""

    def __init__(self, faps: FapAnimator, trajectory: Trajectory):
        self.faps = faps
        rig = faps.rig
        self.rig = rig
        self.trajectory = trajectory
        fdps = rig.fdps
        self.rows = np.array([fdps.index(p) for p in trajectory.points])
        target = rig.fapu
        try:
            source = _partial_fapu(trajectory)
        except StudioError:
            source = None
        scale = np.ones((len(self.rows), 3))
        for k, pid in enumerate(trajectory.points):
            lower = int(pid.split(".")[0]) in LOWER_GROUPS
            if source is None:
                s = (rig.scale, rig.scale)
            elif lower:
                s = (target.MW0 / source.MW0, target.MNS0 / source.MNS0)
            else:
                s = (target.ES0 / source.ES0, target.ENS0 / source.ENS0)
            scale[k] = [s[0], s[1], s[1]]
        self.scale = scale
        at = _fdp_basis(rig)[self.rows]  # (p, 3, A)
        muscle_rows = [k for k, pid in enumerate(trajectory.points) if pid not in JOINT_POINTS]
        self.muscle_rows = np.array(muscle_rows, dtype=int)
        self.P = at[self.muscle_rows].reshape(-1, at.shape[2]) if len(muscle_rows) else np.zeros((0, at.shape[2]))
        self._at = at  # to predict what the muscles do to the joint points
        self.A = np.vstack([self.P, np.diag(rig.activation_ridge(POINT_RIDGE))])
        self.index = {p: k for k, p in enumerate(trajectory.points)}
        self._warm = None

    def state(self, k: int) -> RigState:
        """The rig state of frame ``k``."""
        t = self.trajectory
        delta = (t.frames[k] - t.neutral) * self.scale
        rig, faps = self.rig, self.faps
        st = rig.neutral()
        # The muscles move the chin and the lids a little too (a smile lifts the
        # lower lids), so joints and muscles are solved in turn: the joints take
        # the part of their points' motion the muscles do not explain.
        for _ in range(JOINT_ITERATIONS):
            by_muscles = self._at @ st.contractions  # (p, 3)
            if "2.1" in self.index:
                k = self.index["2.1"]
                drop = -(delta[k, 1] - by_muscles[k, 1])
                st.jaw_open = float(np.interp(drop, faps._jaw_table[1], faps._jaw_table[0]))
            for j, pid in enumerate(("3.1", "3.2", "3.3", "3.4")):
                if pid in self.index:
                    k = self.index[pid]
                    dy = delta[k, 1] - by_muscles[k, 1]
                    closures, travel = faps._lid_tables[j]
                    st.lid_close[j] = float(np.interp(-dy if j < 2 else dy, travel, closures))
            if not len(self.muscle_rows):
                break
            joints = replace(st, contractions=np.zeros_like(st.contractions))
            rows = self.rows[self.muscle_rows]
            joint_only = rig.fdps.positions(rig.deform(joints))[rows] - rig.points[rows]
            goal = (delta[self.muscle_rows] - joint_only).reshape(-1)
            b = np.concatenate([goal, np.zeros(self.A.shape[1])])
            lo, hi = faps.rig.bounds
            self._warm = bounded_lstsq(self.A, b, lo, hi, self._warm)  # neighbouring frames: similar bounds
            st.contractions = self._warm.x
        return st

    def states(self):
        for k in range(len(self.trajectory)):
            yield self.state(k)


def _partial_fapu(trajectory: Trajectory):
    needed = ("3.1", "3.3", "3.5", "3.6", "9.15", "2.2", "8.3", "8.4")
    if not all(p in trajectory.points for p in needed):
        raise StudioError("trajectory lacks the FAPU points")
    from ..generic.feature_points import load_feature_points

    fdps = load_feature_points()
    full = np.zeros((len(fdps), 3))
    for k, pid in enumerate(trajectory.points):
        full[fdps.index(pid)] = trajectory.neutral[k]
    return compute_fapu(full, fdps)
