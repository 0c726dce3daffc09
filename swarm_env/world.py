"""The pymunk world: trees as static circles, walls at the border, agents as small discs.

One :class:`SwarmWorld` is one episode's physics. It is built fresh on every reset (as
PettingZoo's pistonball does): a new ``pymunk.Space`` with no gravity, the trees and four
walls as static shapes on ``space.static_body``, and one dynamic disc per agent.

Agents are velocity-commanded: at the start of each control period of ``control_period``
seconds every agent's body velocity is set to its command, then the space takes
``substeps`` equal steps. Contacts with trees, walls and (optionally) other agents are
resolved by pymunk's solver (inelastic, frictionless). At 1 m/s and the default 20
sub-steps an agent moves 5 mm per sub-step, a tenth of its radius, so it cannot tunnel
through anything, and a new contact sinks in by at most that much before the solver
pushes it out (half the overlap per sub-step, :data:`OVERLAP_CORRECTION`). In a crowd
pressed against a tree, pushes between agents can briefly give an agent more than its
commanded speed.

Positions and velocities go in and out of pymunk through its batch API
(:mod:`pymunk.batch`, pymunk >= 7), one call each per control period.

``threads=2`` steps the space with pymunk's threaded solver (``pymunk.Space(threaded=True)``
with ``space.threads = 2``: Chipmunk's "hasty" space). Only its impulse solver runs on two
threads, and only in a physics step with more than 50 contacts: each thread then makes half
of the solver's iterations over every contact at the same time, both writing the velocities
of the bodies they share without locks, so the result depends on how the threads
interleave. Such runs are not deterministic (the same seed and actions can give different
positions, and not those of ``threads=1``). A step with 50 contacts or fewer is solved on
one thread as the ordinary space solves it. pymunk ignores the option on Windows, which has
no threaded solver. The default ``threads=1`` is pymunk's ordinary space: every run
bit-identical. BENCHMARKS.md records what the second thread buys.

A world pickles and deep-copies, and the copy continues bit-identically. pymunk copies a
space with its bodies, shapes and cached contacts (the solver's accumulated impulses
included), but builds a fresh collision index (a bounding-box tree) for the copy, and the
order in which an index reports the touching pairs is the order in which the solver
visits the contacts: a copy of a space that has been stepped for a while diverges from it
after one step. So pickling a world re-indexes the original as well (it swaps its space for
pymunk's copy of it, which is the same physical state); from then on the original and every
copy continue identically. A world that is never copied is never re-indexed.

Disturbances (:mod:`swarm_env.disturbances`) use two more abilities, which change nothing
until called: :meth:`SwarmWorld.make_trees_kinematic` turns chosen trees into kinematic
bodies that move at the velocities :meth:`SwarmWorld.set_tree_velocities` gives them
(infinite mass: they push agents and nothing pushes them), and :meth:`SwarmWorld.freeze`
turns chosen agents into kinematic bodies at rest, obstacles the others collide with. Two
kinematic bodies never collide in pymunk (nor a kinematic body and a wall or a static tree),
so whoever moves trees keeps them off the walls, the static trees and the frozen agents.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import Any

import numpy as np
import pymunk
import pymunk.batch as pb

from planners.obstacles import Circle
from planners.validation import check_float, check_int

__all__ = [
    "AGENT_MASS",
    "AGENT_RADIUS",
    "COLLISION_SLOP",
    "CONTROL_PERIOD",
    "MAX_THREADS",
    "OVERLAP_CORRECTION",
    "SUBSTEPS",
    "WALL_THICKNESS",
    "SwarmWorld",
]

#: Seconds between two velocity commands.
CONTROL_PERIOD = 0.1
#: Physics steps per control period (5 mm per step at 1 m/s).
SUBSTEPS = 20
#: Overlap (m) pymunk allows between touching shapes before it pushes them apart.
COLLISION_SLOP = 1e-3
#: Fraction of an overlap pymunk's solver removes in one physics step (its default is
#: about 6% at our step; a pile of agents pushed into a tree then sinks in by centimetres).
OVERLAP_CORRECTION = 0.5
#: Thickness (m) of the walls, which lie wholly outside the workspace.
WALL_THICKNESS = 1.0
#: Radius (m) of an agent's disc: the one value the forests, the env and the world default to.
AGENT_RADIUS = 0.05
#: Mass (kg) of an agent's disc; only ratios matter when agents push each other.
AGENT_MASS = 1.0
#: The most threads pymunk's threaded solver uses.
MAX_THREADS = 2

_AGENT_GROUP = 1


class SwarmWorld:
    """Trees, walls and agents in a pymunk space, stepped one control period at a time.

    Parameters
    ----------
    trees : sequence of Circle
        Static circular obstacles.
    bounds : ((x_min, y_min), (x_max, y_max))
        The walled workspace.
    positions : array-like, shape (n_agents, 2)
        Initial agent centres; they should not overlap trees, walls or each other.
    agent_radius : float
        Radius of every agent's disc, metres.
    agent_collisions : bool
        Whether agents collide with one another (they always collide with trees and walls).
    control_period : float
        Seconds per call of :meth:`step`.
    substeps : int
        pymunk steps per control period.
    threads : int, 1 or 2
        Threads of pymunk's solver; 2 uses its threaded solver, whose results differ from
        run to run once a physics step has more than 50 contacts (see the module notes).
        1, the default, is deterministic.

    Attributes
    ----------
    space : pymunk.Space
    bodies : list of pymunk.Body
        The agents' bodies, in agent order.
    trees : tuple of Circle
        The trees as built (where the moving ones started).
    moving_trees : ndarray of int, shape (m,)
        Indices of the trees made kinematic (:meth:`make_trees_kinematic`); empty by default.
    """

    def __init__(
        self,
        trees: Sequence[Circle],
        bounds: Any,
        positions: Any,
        *,
        agent_radius: float = AGENT_RADIUS,
        agent_collisions: bool = True,
        control_period: float = CONTROL_PERIOD,
        substeps: int = SUBSTEPS,
        threads: int = 1,
    ) -> None:
        (x0, y0), (x1, y1) = bounds
        self.bounds = ((float(x0), float(y0)), (float(x1), float(y1)))
        self.agent_radius = check_float(agent_radius, "agent_radius", low=0.0, low_open=True)
        self.control_period = check_float(control_period, "control_period", low=0.0, low_open=True)
        self.substeps = check_int(substeps, "substeps", low=1)
        self._dt = self.control_period / self.substeps
        self.threads = check_int(threads, "threads", low=1, high=MAX_THREADS)

        if self.threads > 1:
            space = pymunk.Space(threaded=True)
            space.threads = self.threads
        else:
            space = pymunk.Space()
        space.gravity = (0.0, 0.0)
        space.damping = 1.0
        space.collision_slop = COLLISION_SLOP
        # pymunk's collision_bias is the fraction of an overlap left after one second.
        space.collision_bias = (1.0 - OVERLAP_CORRECTION) ** (1.0 / self._dt)
        static = space.static_body
        shapes: list[pymunk.Shape] = []
        self.trees = tuple(trees)
        for tree in self.trees:
            shapes.append(pymunk.Circle(static, tree.radius, offset=tree.center))
        self._tree_shapes = shapes[: len(self.trees)]
        w = WALL_THICKNESS
        corners = [(x0 - w, y0 - w), (x1 + w, y0 - w), (x1 + w, y1 + w), (x0 - w, y1 + w)]
        for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
            shapes.append(pymunk.Segment(static, a, b, w))
        for shape in shapes:
            shape.friction = 0.0
            shape.elasticity = 0.0
        space.add(*shapes)

        P = np.asarray(positions, dtype=np.float64)
        moment = pymunk.moment_for_circle(AGENT_MASS, 0.0, self.agent_radius)
        agent_filter = (
            pymunk.ShapeFilter()
            if agent_collisions
            else pymunk.ShapeFilter(group=_AGENT_GROUP)  # one group: no agent-agent contact
        )
        self.bodies: list[pymunk.Body] = []
        for x, y in P:
            body = pymunk.Body(AGENT_MASS, moment)
            body.position = (float(x), float(y))
            shape = pymunk.Circle(body, self.agent_radius)
            shape.friction = 0.0
            shape.elasticity = 0.0
            shape.filter = agent_filter
            space.add(body, shape)
            self.bodies.append(body)
        self.space = space
        self.n_agents = len(self.bodies)
        self.moving_trees = np.zeros(0, dtype=np.intp)  # indices into trees
        self._tree_bodies: list[pymunk.Body] = []
        self._tree_velocities = np.zeros((0, 2))
        self._frozen = np.zeros(self.n_agents, dtype=bool)
        self._attach()

    def _attach(self) -> None:
        """Map pymunk's batch order to agent indices and make the batch buffers."""
        # The batch API walks the space's bodies in its own order (the static body
        # included); map that order to agent indices once per space.
        buf = pb.Buffer()
        pb.get_space_bodies(self.space, pb.BodyFields.BODY_ID, buf)
        ids = np.frombuffer(buf.int_buf(), dtype=np.uintp).copy()
        index = {body.id: i for i, body in enumerate(self.bodies)}
        rows = np.array([index.get(int(i), -1) for i in ids], dtype=np.intp)
        self._agent_rows = np.flatnonzero(rows >= 0)
        self._agent_of_row = rows[self._agent_rows]
        if self._agent_of_row.size != self.n_agents:
            raise RuntimeError("pymunk's batch API did not list every agent body once")
        self._frozen_rows = self._agent_rows[self._frozen[self._agent_of_row]]
        tree_index = {body.id: j for j, body in enumerate(self._tree_bodies)}
        tree_rows = np.array([tree_index.get(int(i), -1) for i in ids], dtype=np.intp)
        self._tree_rows = np.flatnonzero(tree_rows >= 0)
        self._tree_of_row = tree_rows[self._tree_rows]
        if self._tree_of_row.size != len(self._tree_bodies):
            raise RuntimeError("pymunk's batch API did not list every moving tree once")
        self._velocity_records = np.zeros((ids.size, 2))
        self._read_buffer = pb.Buffer()
        self._write_buffer = pb.Buffer()
        self._write_buffer.set_float_buf(self._velocity_records)
        self._read_state()

    # -- pickling -----------------------------------------------------------------------

    def reindex(self) -> None:
        """Swap the space for pymunk's copy of it: the same state, a fresh collision index.

        A copy of this world made right after continues bit-identically with it (see the
        module notes); :meth:`__getstate__` calls this first.
        """
        memo: dict[int, Any] = {}
        self.space = copy.deepcopy(self.space, memo)
        self.bodies = [memo[id(body)] for body in self.bodies]
        self._tree_bodies = [memo[id(body)] for body in self._tree_bodies]
        self._tree_shapes = [memo.get(id(shape), shape) for shape in self._tree_shapes]
        self._attach()

    def __getstate__(self) -> dict[str, Any]:
        """The state without pymunk's batch buffers (which do not pickle); re-indexes self."""
        self.reindex()
        skip = {"_read_buffer", "_write_buffer", "_velocity_records", "_agent_rows"}
        skip |= {"_agent_of_row", "_positions", "_velocities", "_frozen_rows"}
        skip |= {"_tree_rows", "_tree_of_row"}
        return {k: v for k, v in self.__dict__.items() if k not in skip}

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Restore the state and rebuild the batch buffers."""
        self.__dict__.update(state)
        self._attach()

    # -- state --------------------------------------------------------------------------

    @property
    def positions(self) -> np.ndarray:
        """Agent centres, shape (n_agents, 2), metres (read-only; a new array each step)."""
        return self._positions

    @property
    def velocities(self) -> np.ndarray:
        """Agent velocities after the last step, shape (n_agents, 2), m/s (read-only)."""
        return self._velocities

    def _read_state(self) -> None:
        buf = self._read_buffer
        buf.clear()
        pb.get_space_bodies(self.space, _POS_VEL, buf)
        records = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 4)
        rows = records[self._agent_rows]
        # Fresh arrays every step: arrays handed out earlier stay snapshots of their step.
        positions = np.empty((self.n_agents, 2))
        velocities = np.empty((self.n_agents, 2))
        positions[self._agent_of_row] = rows[:, _POS]
        velocities[self._agent_of_row] = rows[:, _VEL]
        positions.setflags(write=False)
        velocities.setflags(write=False)
        self._positions, self._velocities = positions, velocities

    # -- moving trees and frozen agents --------------------------------------------------

    def make_trees_kinematic(self, indices: Any) -> None:
        """Turn the trees ``indices`` (into :attr:`trees`) into kinematic bodies.

        Each becomes a pymunk kinematic body at its centre carrying its circle, at rest until
        :meth:`set_tree_velocities` moves it; agents collide with it as with a static tree.
        May be called once per world, before the first :meth:`step`.

        Parameters
        ----------
        indices : array-like of int, shape (m,)
            Distinct tree indices; their order is the order of :attr:`tree_positions`.

        Raises
        ------
        ValueError
            On an index out of range or repeated, or a second call.
        """
        if self.moving_trees.size:
            raise ValueError("make_trees_kinematic may be called once per world")
        idx = np.asarray(indices, dtype=np.intp).reshape(-1)
        if idx.size != np.unique(idx).size or ((idx < 0) | (idx >= len(self.trees))).any():
            raise ValueError(
                f"indices must be distinct tree indices in [0, {len(self.trees)}); got "
                f"{idx.tolist()}"
            )
        if not idx.size:
            return
        for j in idx:
            tree = self.trees[j]
            self.space.remove(self._tree_shapes[j])
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = tuple(float(c) for c in tree.center)
            shape = pymunk.Circle(body, tree.radius)
            shape.friction = 0.0
            shape.elasticity = 0.0
            self.space.add(body, shape)
            self._tree_bodies.append(body)
        self.moving_trees = idx
        self._tree_velocities = np.zeros((idx.size, 2))
        self._attach()

    def set_tree_velocities(self, velocities: Any) -> None:
        """Velocities (m/s) of the moving trees for the next :meth:`step`, shape (m, 2)."""
        v = np.asarray(velocities, dtype=np.float64)
        if v.shape != self._tree_velocities.shape or not np.isfinite(v).all():
            raise ValueError(
                f"tree velocities must be finite of shape {self._tree_velocities.shape}; got "
                f"shape {v.shape}"
            )
        self._tree_velocities = v.copy()

    @property
    def tree_positions(self) -> np.ndarray:
        """Centres of the moving trees now, shape (m, 2), in :attr:`moving_trees` order."""
        return np.array([tuple(b.position) for b in self._tree_bodies], dtype=np.float64).reshape(
            -1, 2
        )

    def current_trees(self) -> tuple[Circle, ...]:
        """Every tree where it is now: :attr:`trees` with the moving ones moved."""
        trees = list(self.trees)
        for j, center in zip(self.moving_trees, self.tree_positions, strict=True):
            trees[j] = Circle(tuple(float(c) for c in center), trees[j].radius)
        return tuple(trees)

    def freeze(self, agents: Any) -> None:
        """Stop the agents ``agents`` for good: kinematic bodies at rest, obstacles to others.

        A frozen agent keeps its position exactly and ignores its commands; others collide
        with it as with a tree. Freezing a frozen agent again does nothing.

        Parameters
        ----------
        agents : array-like of int
            Agent indices.
        """
        idx = np.asarray(agents, dtype=np.intp).reshape(-1)
        if ((idx < 0) | (idx >= self.n_agents)).any():
            raise ValueError(f"agents must be in [0, {self.n_agents}); got {idx.tolist()}")
        new = idx[~self._frozen[idx]]
        if not new.size:
            return
        for i in np.unique(new):
            body = self.bodies[i]
            body.body_type = pymunk.Body.KINEMATIC
            body.velocity = (0.0, 0.0)
            for shape in body.shapes:  # an obstacle even when agents pass through each other
                shape.filter = pymunk.ShapeFilter()
        self._frozen[new] = True
        self._attach()

    @property
    def frozen(self) -> np.ndarray:
        """Which agents are frozen, shape (n_agents,) of bool (a copy)."""
        return self._frozen.copy()

    # -- dynamics -----------------------------------------------------------------------

    def step(self, velocities: np.ndarray) -> None:
        """Command velocities for one control period and advance the physics.

        Parameters
        ----------
        velocities : ndarray, shape (n_agents, 2)
            Commanded velocities, m/s, already validated and limited by the caller (a
            frozen agent's row is ignored).
        """
        self._velocity_records[self._agent_rows] = velocities[self._agent_of_row]
        if self._frozen_rows.size:
            self._velocity_records[self._frozen_rows] = 0.0
        if self._tree_rows.size:
            self._velocity_records[self._tree_rows] = self._tree_velocities[self._tree_of_row]
        pb.set_space_bodies(self.space, pb.BodyFields.VELOCITY, self._write_buffer)
        step, dt = self.space.step, self._dt
        for _ in range(self.substeps):
            step(dt)
        self._read_state()

    def __repr__(self) -> str:
        return (
            f"SwarmWorld(n_agents={self.n_agents}, agent_radius={self.agent_radius}, "
            f"substeps={self.substeps}, dt={self._dt:g}, threads={self.threads})"
        )


_POS_VEL = pb.BodyFields.POSITION | pb.BodyFields.VELOCITY
_LAYOUT = pb.get_body_layout(_POS_VEL)
if _LAYOUT.float_stride != 4:  # pragma: no cover - a pymunk layout change
    raise ImportError(f"unexpected pymunk batch layout: stride {_LAYOUT.float_stride}")
_POS = slice(_LAYOUT[pb.BodyFields.POSITION][0], _LAYOUT[pb.BodyFields.POSITION][0] + 2)
_VEL = slice(_LAYOUT[pb.BodyFields.VELOCITY][0], _LAYOUT[pb.BodyFields.VELOCITY][0] + 2)
