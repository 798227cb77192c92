"""The articulated body: a kinematic tree of superquadric parts (paper 2.1).

The state is one float64 vector ``x = (x_a, x_d, x_i)``:

* ``x_a`` joint parameters: the root's translation ``root_tx root_ty root_tz``
  and rotation ``root_ry root_rx root_rz`` (applied in that order, heading
  first), then 28 joint angles (lumbar 3, neck 3, shoulders 3, elbows 1,
  wrists 2, hips 3, knees 1, ankles 1), each with anatomical limits;
* ``x_d`` the 9 deformable shape parameters of every part (see
  :mod:`superquadric`), named ``<part>.<shape name>``;
* ``x_i`` 8 internal proportions: the hip, clavicle (shoulder) and skull-tip
  joint positions, shared by the left and right sides (mirrored in x).

Frames: world right-handed with y up; at rest every part frame is aligned
with the world and the body faces +z, its left side towards +x. A part's frame
sits at the joint that carries it; its superquadric is centred at ``center``
in that frame. Positive angles mean flexion, abduction or outward rotation on
both sides (the right side's axes are mirrored).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from silpose.kernels.projection import Articulation, articulation
from silpose.kernels.visible import Incidence, incidence

from . import superquadric as sq
from .anatomy import PROPORTIONS, ROOT_DOFS, Dof, Part, default_parts

_NEXT, _PREV = np.array([1, 2, 0]), np.array([2, 0, 1])  # a × b = a[_NEXT] b[_PREV] − a[_PREV] b[_NEXT]


@dataclass(frozen=True)
class Kinematics:
    """World frames of every part and the twists of the kinematic parameters, for one x."""

    rotation: np.ndarray     # (P, 3, 3) part frame → world
    origin: np.ndarray       # (P, 3) joint positions (part frame origins) in the world
    twists: np.ndarray       # (6, K) (ω, v0): a moved point has velocity ω × p + v0
    twist_param: np.ndarray  # (K,) index of the parameter each twist belongs to
    twist_part: np.ndarray   # (K,) part whose subtree the twist moves


@dataclass(frozen=True)
class Mesh:
    vertices: np.ndarray       # (N, 3) world
    triangles: np.ndarray      # (T, 3)
    vertex_part: np.ndarray    # (N,) part index of each vertex
    triangle_part: np.ndarray  # (T,)


@dataclass(eq=False)
class BodyModel:
    """Articulated superquadric body with a named, bounded parameter vector."""

    parts: tuple
    rings: int = 15
    segments: int = 24
    estimated: np.ndarray = field(default=None)

    def __post_init__(self):
        names = [d.name for d in ROOT_DOFS] + [d.name for p in self.parts for d in p.dofs]
        self.n_joint = len(names)
        names += [f"{p.name}.{s}" for p in self.parts for s in sq.SHAPE_NAMES]
        names += [name for name, *_ in PROPORTIONS]
        self.param_names = names
        self.index = {n: i for i, n in enumerate(names)}
        self.part_index = {p.name: i for i, p in enumerate(self.parts)}
        if self.estimated is None:
            self.estimated = self.joint_mask.copy()
        self.grid = sq.angular_grid(self.rings, self.segments)
        self._shape_cache: tuple[bytes, np.ndarray] | None = None
        self._articulations: dict[bytes, Articulation] = {}

    @classmethod
    def default(cls, rings: int = 15, segments: int = 24) -> "BodyModel":
        """The default 17-part body; ``rings × segments + 2`` nodes per part (6,154 by default).

        Examples
        --------
        >>> model = BodyModel.default()
        >>> len(model.parts), model.n_nodes, len(model.param_names), int(model.estimated.sum())
        (17, 6154, 195, 34)
        >>> x = model.pose(l_knee=0.5)              # the rest pose with one joint bent (rad)
        >>> model.joint_positions(x).shape[1]
        3
        """
        return cls(default_parts(), rings, segments)

    # ------------------------------------------------------------------ parameter layout
    @cached_property
    def joint_mask(self) -> np.ndarray:
        m = np.zeros(len(self.param_names), bool)
        m[: self.n_joint] = True
        return m

    @cached_property
    def shape_slice(self) -> slice:
        return slice(self.n_joint, self.n_joint + 9 * len(self.parts))

    @cached_property
    def proportion_slice(self) -> slice:
        return slice(self.shape_slice.stop, len(self.param_names))

    @cached_property
    def limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds of every parameter: radians, metres, shape units."""
        dofs = list(ROOT_DOFS) + [d for p in self.parts for d in p.dofs]
        lo = [d.lower for d in dofs] + list(np.tile(sq.SHAPE_LOWER, len(self.parts)))
        hi = [d.upper for d in dofs] + list(np.tile(sq.SHAPE_UPPER, len(self.parts)))
        lo += [p[2] for p in PROPORTIONS]
        hi += [p[3] for p in PROPORTIONS]
        return np.array(lo), np.array(hi)

    @cached_property
    def _within(self) -> tuple[np.ndarray, np.ndarray]:
        """The limits widened by the 1e-9 that :meth:`check` tolerates."""
        lo, hi = self.limits
        return lo - 1e-9, hi + 1e-9

    @property
    def n_nodes(self) -> int:
        return self.grid.n_nodes * len(self.parts)

    @property
    def n_triangles(self) -> int:
        return len(self.grid.triangles) * len(self.parts)

    def rest_pose(self) -> np.ndarray:
        """Upright at the world origin, feet on y = 0, facing +z, arms slightly away from the body."""
        return self._rest.copy()

    @cached_property
    def _rest(self) -> np.ndarray:
        x = np.zeros(len(self.param_names))
        for d in (d for p in self.parts for d in p.dofs):
            x[self.index[d.name]] = d.rest
        x[self.shape_slice] = np.concatenate([p.shape for p in self.parts])
        x[self.proportion_slice] = [p[1] for p in PROPORTIONS]
        x[self.index["root_ty"]] -= self.mesh(x).vertices[:, 1].min()
        return x

    def pose(self, base: np.ndarray | None = None, **values: float) -> np.ndarray:
        """A copy of ``base`` (default: the rest pose) with named parameters set (radians, metres)."""
        x = self.rest_pose() if base is None else np.array(base, dtype=np.float64)
        for name, v in values.items():
            x[self._index_of(name)] = v
        return x

    def _index_of(self, name: str) -> int:
        try:
            return self.index[name]
        except KeyError:
            raise ValueError(f"unknown parameter name {name!r}") from None

    def check(self, params, *, clip: bool = False) -> np.ndarray:
        """Validate a parameter vector: shape, finiteness and (unless ``clip``) limits."""
        x = np.asarray(params, dtype=np.float64)
        if x.shape != (len(self.param_names),):
            raise ValueError(f"parameter vector must have shape ({len(self.param_names)},), got {x.shape}")
        if not clip and ((x >= self._within[0]) & (x <= self._within[1])).all():  # NaN fails this
            return x
        bad = ~np.isfinite(x)
        if bad.any():
            raise ValueError(f"parameters are not finite: {[self.param_names[i] for i in np.flatnonzero(bad)][:5]}")
        lo, hi = self.limits
        if clip:
            return np.clip(x, lo, hi)
        out = np.flatnonzero((x < self._within[0]) | (x > self._within[1]))
        if out.size:
            i = out[0]
            raise ValueError(f"parameter {self.param_names[i]} = {x[i]:.4g} outside its limits "
                             f"[{lo[i]:.4g}, {hi[i]:.4g}]" + (f" (+{out.size - 1} more)" if out.size > 1 else ""))
        return x

    # ------------------------------------------------------------------ kinematics
    @cached_property
    def _chain(self):
        """The tree as index tuples, parents before children, and the static twist layout.

        Per part: (part, parent or -1, rest offset, ((param, component, coef), ...)
        for its proportions, ((param, axis, sign), ...) for its rotations).
        Twist order: root translation, then per part its proportions and rotations.
        """
        root_rot = tuple((self.index[d.name], d.axis, d.sign) for d in ROOT_DOFS[3:])
        chain, tparam, tpart = [], [0, 1, 2], [0, 0, 0]
        for i, part in enumerate(self.parts):
            parent = -1 if part.parent is None else self.part_index[part.parent]
            props = tuple((self.index[n], comp, coef) for n, comp, coef in part.proportions)
            dofs = root_rot if parent < 0 else tuple((self.index[d.name], d.axis, d.sign) for d in part.dofs)
            chain.append((i, parent, np.array(part.offset, dtype=np.float64), props, dofs))
            tparam += [p for p, *_ in props] + [p for p, *_ in dofs]
            tpart += [i] * (len(props) + len(dofs))
        if chain[0][1] != -1 or any(p >= i for i, p, *_ in chain[1:]):
            raise ValueError("body parts must list the root first and parents before children")
        return chain, np.array(tparam), np.array(tpart, dtype=np.int32)

    @cached_property
    def _fk_layout(self) -> dict:
        """Static arrays of :meth:`kinematics`: the tree with one node per rotation.

        A part is a chain of nodes, one per rotation (one if it has none), the
        first also carrying the joint offset; the last node, n, is the world.
        ``T``: the nodes' 4×4 transforms to their parent node at rest;
        ``entries``: the flat entries of ``T`` that the pose sets (cos, cos, sin,
        −sin of each rotation, the proportions' offsets, the root position);
        ``steps``: the ancestor arrays that compose ``T`` by pointer jumping. The
        ``*_at`` arrays index the composed (world) transforms, flattened: a
        rotation twist's axis (a column of the frame before it) and joint, a
        proportion twist's direction (a column of the parent part's frame), a
        part's frame and joint.
        """
        chain, tparam, _ = self._chain
        parent, first, last, rot, prop, k = [], [], [], [], [], 3
        for i, p, _, props, dofs in chain:
            first.append(len(parent))
            for q, comp, coef in props:
                prop.append((k, first[i], comp, q, coef))
                k += 1
            for j, (q, axis, sign) in enumerate(dofs):
                rot.append((k + j, first[i] + j, first[i], axis, q, sign))
            k += len(dofs)
            parent += [last[p] if p >= 0 else -1] + list(range(first[i], first[i] + len(dofs) - 1))
            last.append(len(parent) - 1)
        n = len(parent)
        parent = np.array(parent + [n])
        parent[parent < 0] = n
        steps, anc = [], parent
        while (anc != n).any():
            steps.append(anc)
            anc = anc[anc]
        T = np.tile(np.eye(4), (n + 1, 1, 1))
        T[first, :3, 3] = [off for _, _, off, *_ in chain]
        rslot, rnode, rjoint, a, rparam = np.array([r[:5] for r in rot]).T
        b, c = (a + 1) % 3, (a + 2) % 3
        qslot, qnode, qcomp, qparam = np.array([q[:4] for q in prop], dtype=int).reshape(-1, 4).T
        col, pos = np.array([0, 4, 8]), np.array([3, 7, 11])   # a 4×4's rotation columns, translation
        tw = np.zeros((len(tparam), 6))
        tw[[0, 1, 2], [3, 4, 5]] = 1.0
        return {
            "T": T, "steps": steps, "tw": tw,
            "entries": np.concatenate([16 * rnode + 5 * b, 16 * rnode + 5 * c, 16 * rnode + 4 * c + b,
                                       16 * rnode + 4 * b + c, 16 * qnode + 4 * qcomp + 3, 16 * first[0] + pos]),
            "rot_slot": rslot, "rot_param": rparam, "rot_sign": np.array([r[5] for r in rot], dtype=np.float64),
            "prop_slot": qslot, "prop_param": qparam, "prop_coef": np.array([q[4] for q in prop], dtype=np.float64),
            "axis_at": 16 * parent[rnode, None] + col + a[:, None], "joint_at": 16 * rjoint[:, None] + pos,
            "direction_at": 16 * parent[qnode, None] + col + qcomp[:, None],
            "frame_at": 16 * np.array(last)[:, None, None] + 4 * np.arange(3)[:, None] + np.arange(3),
            "origin_at": 16 * np.array(first)[:, None] + pos,
        }

    def kinematics(self, params) -> Kinematics:
        """Forward kinematics A(x_a, x_i) and the twist of every kinematic parameter.

        A revolute parameter turning about the world axis w through the joint o
        moves the points of its subtree with velocity w × (p − o) = w × p + o × w;
        the root translation and the proportions (joint offsets) move them with a
        constant velocity. Stacking (ω, v0) per parameter gives all node
        Jacobians in one kernel (:func:`silpose.engine.projection.project_model`).
        A proportion shared by the left and right joints has one twist per side.
        Vectorised: every elementary rotation (the first of a part also moving
        to its joint) is a node of the tree, and the nodes' 4×4 transforms
        compose to the world by pointer jumping: one batched product per
        halving of the depth (4 for the default body), no loop over parts.
        """
        x = np.asarray(params, dtype=np.float64)
        _, tparam, tpart = self._chain
        L = self._fk_layout
        theta = L["rot_sign"] * x.take(L["rot_param"])
        c, s = np.cos(theta), np.sin(theta)
        T = L["T"].copy()
        T.put(L["entries"], np.concatenate([c, c, s, -s, L["prop_coef"] * x.take(L["prop_param"]), x[:3]]))
        for anc in L["steps"]:
            T = np.matmul(T.take(anc, 0), T)
        w = T.take(L["axis_at"]) * L["rot_sign"][:, None]
        o = T.take(L["joint_at"])
        tw = L["tw"].copy()
        tw[L["rot_slot"], :3] = w
        tw[L["rot_slot"], 3:] = o.take(_NEXT, 1) * w.take(_PREV, 1) - o.take(_PREV, 1) * w.take(_NEXT, 1)
        tw[L["prop_slot"], 3:] = T.take(L["direction_at"]) * L["prop_coef"][:, None]
        return Kinematics(T.take(L["frame_at"]), T.take(L["origin_at"]), tw.T, tparam, tpart)

    @cached_property
    def ancestors(self) -> np.ndarray:
        """(parts, parts) 0/1: ``[m, j]`` is 1 when part j is m itself or an ancestor of m."""
        n = len(self.parts)
        A = np.eye(n, dtype=bool)
        for m, part in enumerate(self.parts):
            q = part.parent
            while q is not None:
                A[m, self.part_index[q]] = True
                q = self.parts[self.part_index[q]].parent
        return A.astype(np.int32)

    def articulation(self, columns) -> Articulation:
        """Which twists of :meth:`kinematics` move which mesh nodes, into the Jacobian
        columns of the parameters ``columns`` (:func:`~silpose.kernels.projection.articulation`).
        Cached for the last few column sets."""
        columns = np.asarray(columns, dtype=int)
        key = columns.tobytes()
        if key not in self._articulations:
            if len(self._articulations) >= 8:
                self._articulations.pop(next(iter(self._articulations)))
            _, tparam, tpart = self._chain
            column_of = np.full(len(self.param_names), -1)
            column_of[columns] = np.arange(columns.size)
            self._articulations[key] = articulation(self.vertex_part, tpart, self.ancestors,
                                                    column_of[tparam], columns.size)
        return self._articulations[key]

    def point_jacobians(self, kin: Kinematics, points, point_part, columns) -> np.ndarray:
        """(S, 3, K) ∂p/∂x of world points rigidly attached to parts, for parameter ``columns``.

        For a few points (the prior's spheres): ω_k × p + v_k from the twists
        that move each point's part (:meth:`Articulation.twist_matrix`), the
        same twists the mesh nodes' Jacobians use (:mod:`silpose.engine.projection`).
        """
        points = np.asarray(points, dtype=np.float64)
        T = self.articulation(columns).twist_matrix(kin.twists)[np.asarray(point_part)]   # (S, 6, K)
        return np.cross(T[:, :3], points[:, :, None], axis=1) + T[:, 3:]

    # ------------------------------------------------------------------ geometry
    def local_nodes(self, params) -> np.ndarray:
        """(parts, M, 3) superquadric nodes D_p(x_d, u_i) of every part in its own frame."""
        x = np.asarray(params, dtype=np.float64)
        shapes = x[self.shape_slice]
        key = shapes.tobytes()
        if self._shape_cache is None or self._shape_cache[0] != key:
            pts = np.stack([sq.surface(s, self.grid) for s in shapes.reshape(-1, 9)])
            pts += np.array([p.center for p in self.parts])[:, None, :]
            self._shape_cache = (key, pts)
        return self._shape_cache[1]

    def mesh(self, params, kin: Kinematics | None = None) -> Mesh:
        """World mesh of the whole body: nodes p_i(x) = A(x_a, x_i, D_p(x_d, u_i))."""
        kin = kin or self.kinematics(params)
        local = self.local_nodes(params)
        verts = np.matmul(local, kin.rotation.transpose(0, 2, 1)) + kin.origin[:, None, :]
        return Mesh(verts.reshape(-1, 3), self.triangles, self.vertex_part, self.triangle_part)

    @cached_property
    def triangles(self) -> np.ndarray:
        m = self.grid.n_nodes
        return np.concatenate([self.grid.triangles + i * m for i in range(len(self.parts))]).astype(np.int32)

    @cached_property
    def incidence(self) -> Incidence:
        """The triangles' corners grouped by node, for :func:`~silpose.kernels.visible_area`."""
        return incidence(self.triangles, self.n_nodes)

    @cached_property
    def vertex_part(self) -> np.ndarray:
        return np.repeat(np.arange(len(self.parts), dtype=np.int32), self.grid.n_nodes)

    @cached_property
    def triangle_part(self) -> np.ndarray:
        return np.repeat(np.arange(len(self.parts), dtype=np.int32), len(self.grid.triangles))

    @property
    def joint_names(self) -> list[str]:
        """Names of :meth:`joint_positions`' rows: every part's joint, then end points."""
        return [p.joint for p in self.parts] + ["head_top", "l_fingertip", "r_fingertip", "l_toe", "r_toe"]

    def joint_positions(self, params) -> np.ndarray:
        """(J, 3) world positions of the joints (``joint_names``), for accuracy metrics."""
        kin = self.kinematics(params)
        x = np.asarray(params, dtype=np.float64)
        ends = []
        for part, local in (("head", (0, 1, 0)), ("l_hand", (0, -1, 0)), ("r_hand", (0, -1, 0)),
                            ("l_foot", (0, 0, 1)), ("r_foot", (0, 0, 1))):
            i = self.part_index[part]
            a = x[self.shape_slice].reshape(-1, 9)[i, :3]
            p_local = np.array(self.parts[i].center) + np.array(local) * a
            ends.append(kin.rotation[i] @ p_local + kin.origin[i])
        return np.concatenate([kin.origin, np.array(ends)])

    # ------------------------------------------------------------------ JSON
    def to_json_dict(self, params, *, names=None, degrees: bool = True) -> dict:
        """``{name: value}`` for the joint parameters (or ``names``); angles in degrees if asked."""
        x = self.check(params)
        names = names or self.param_names[: self.n_joint]
        out = {"units": "deg"} if degrees else {}
        for n in names:
            v = float(x[self._index_of(n)])
            out[n] = np.degrees(v) if degrees and self._is_angle(n) else v
        return out

    def from_json_dict(self, data: dict, base=None) -> np.ndarray:
        """Parameters from ``{name: value}`` (``"units": "deg"`` for degrees), over ``base``."""
        if not isinstance(data, dict):
            raise ValueError("a pose must be a JSON object {name: value}")
        data = dict(data)
        units = data.pop("units", "rad")
        if units not in ("rad", "deg"):
            raise ValueError(f"pose units must be 'rad' or 'deg', got {units!r}")
        unknown = [n for n in data if n not in self.index]
        if unknown:
            raise ValueError(f"unknown parameter name(s) in pose: {', '.join(map(str, unknown[:5]))}")
        x = self.rest_pose() if base is None else np.array(base, dtype=np.float64)
        for n, v in data.items():
            try:
                v = float(v)
            except (TypeError, ValueError):
                raise ValueError(f"pose value for {n!r} is not a number: {v!r}") from None
            x[self.index[n]] = np.radians(v) if units == "deg" and self._is_angle(n) else v
        return self.check(x)

    def _is_angle(self, name: str) -> bool:
        i = self.index[name]
        return (i < self.n_joint and name not in ("root_tx", "root_ty", "root_tz")) or name.endswith(".bend_dir")

    def save_pose(self, path, params, **kwargs) -> None:
        with open(path, "w") as fh:
            json.dump(self.to_json_dict(params, **kwargs), fh, indent=2)

    def load_pose(self, path, base=None) -> np.ndarray:
        """Parameters from a pose JSON file (:meth:`from_json_dict`); a file that is not
        UTF-8 JSON is a ``ValueError`` that names it."""
        try:
            with open(path, encoding="utf-8") as fh:
                data = json.load(fh)
        except json.JSONDecodeError as exc:
            raise ValueError(f"pose file {path} is not valid JSON ({exc.msg}, line {exc.lineno})") from None
        except UnicodeDecodeError:
            raise ValueError(f"pose file {path} is not a JSON text file (binary data)") from None
        return self.from_json_dict(data, base)
