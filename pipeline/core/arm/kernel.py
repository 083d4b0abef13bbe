"""The compiled kernel of the 7-DoF arm: forward kinematics and point Jacobians (numba).

This module is the one place where the chain of ``ARM_MODEL.md`` is computed.
Everything else calls it: the numpy API (:mod:`pipeline.core.arm.chain`, hence the
marker models, calibration and synthetic data), the EKF's inner loop
(:mod:`pipeline.stages.identify.ekf`) and the planner
(:mod:`pipeline.stages.plan.obstacles`).

What it computes, for one pose (to be called from other compiled code) and for
batches of poses:

* the rotation chain ``R_k = R_{k-1} Rot(axis_k, q_k)``, stored as a
  workspace ``work`` of shape (8, 3, 3) where ``work[k]`` is the rotation
  after the first ``k`` joints (``work[3]``, ``work[5]``, ``work[7]`` are the
  upper-arm, forearm and hand frames);
* the joint centres (shoulder, elbow, wrist) and each joint's world axis
  ``a_j`` (the rotation before joint ``j`` applied to its local axis);
* points rigidly attached to a segment, ``p = o_seg + R_seg c`` (markers; the
  elbow, wrist and hand centre are the special case ``c = (0, l, 0)``), and
  their Jacobians, column ``j`` being ``a_j x (p - o_j)`` for the joints
  upstream of the point's segment and zero beyond.

Lengths are in mm and angles in rad throughout.

Flavours: one source, compiled twice
------------------------------------
The kernel's functions are written once, below, as plain Python, and
:func:`_compile` compiles them into two flavours (:data:`EXACT`,
:data:`FMA`) that differ only in floating-point rounding, both strict IEEE
(no ``fastmath``: its contraction and reassociation would make results
depend on whether numba had just compiled the code or loaded it from its
cache):

* :data:`EXACT` - every product and sum rounded on its own: the EKF's hot
  path (:mod:`pipeline.stages.identify.ekf`) and the planner's potential and
  gradient (through :func:`pipeline.core.arm.chain.points_and_jacobian`).
* :data:`FMA` - strict IEEE, except that the rotation composition
  ``R Rot(axis, q)`` is :func:`_rot_right_matmul`: the full 3x3 product
  summed over ``k = 0, 1, 2`` with fused multiply-adds, which is how numpy's
  ``R @ axis_rotation(axis, q)`` rounds (numpy's matmul calls OpenBLAS's
  dgemm, whose kernels accumulate with FMA). The numpy API
  (:mod:`pipeline.core.arm.chain`: marker models, calibration, synthetic data,
  the planner's sampled trajectories) uses this flavour, so its rotations are
  rounded as numpy's matmul on OpenBLAS rounds them, whatever BLAS is
  installed.

The flavours differ in the last bits only (the tests require agreement to
1e-9 mm). IEEE ``+`` and ``*`` are commutative, so operand order inside an
expression does not change :data:`EXACT` or :data:`FMA`; what changes
results in the last bits is where products are fused (FMA). The points,
lever arms and cross products are the same source in every flavour; only
the rotation step has a second (matmul-order) source.

How a flavour is compiled: every kernel function is cloned with its own
globals, in which the names of the other kernel functions refer to the same
flavour's compiled versions, and its own ``__qualname__`` (so that numba's
on-disk cache keeps the flavours apart; its cache key would not tell them
apart otherwise), then ``njit``-ed. Compilation is lazy: a flavour's function is
compiled (or loaded from the cache) on its first call.

Typing: the kernel's source functions carry annotations for mypy (numba
ignores them and infers the types from the arguments of each call). numba
leaves its decorators unannotated; :mod:`pipeline.core.vocabulary.compiled`
gives them their types (``typed_njit``, ``typed_intrinsic``, ``cached_njit``).
"""

from __future__ import annotations

import types
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import types as nb_types

from pipeline.core.arm.geometry import JOINT_AXIS, JOINT_CENTRE, N_JOINTS
from pipeline.core.vocabulary.compiled import cached_njit, typed_intrinsic, typed_njit
from pipeline.core.vocabulary.types import FloatArray, IntArray

_AXIS = np.asarray(JOINT_AXIS, dtype=np.int64)
_JOINT_ORIGIN = np.asarray(JOINT_CENTRE, dtype=np.int64)
# Joint j's own row of ArmPose.joint_origins_mm (one origin per joint).
_OWN_ORIGIN = np.arange(N_JOINTS, dtype=np.int64)


# ----------------------------------------------------------------------------- rotation composition (per flavour)


@typed_intrinsic
def _fma(typingctx: Any, a: Any, b: Any, c: Any) -> tuple[Any, Callable[..., Any]]:  # pragma: no cover - compiled
    """``fma(a, b, c) = a * b + c`` with one rounding (LLVM's ``llvm.fma.f64``).

    Compiled code calls it with three floats; this body is numba's typing
    function (the arguments are numba types) and returns the signature and
    the code generator.
    """
    sig = nb_types.float64(nb_types.float64, nb_types.float64, nb_types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.fma(*args)

    return sig, codegen


def _rot_right(R: FloatArray, axis: int, angle: float, out: FloatArray) -> None:  # pragma: no cover - compiled
    """out = R @ Rot(axis, angle) (3x3), right-handed rotation about a local axis.

    Two products per mixed entry, each rounded on its own (EXACT).
    """
    c = np.cos(angle)
    s = np.sin(angle)
    for i in range(3):
        r0, r1, r2 = R[i, 0], R[i, 1], R[i, 2]
        if axis == 0:
            out[i, 0] = r0
            out[i, 1] = r1 * c + r2 * s
            out[i, 2] = -r1 * s + r2 * c
        elif axis == 1:
            out[i, 0] = r0 * c - r2 * s
            out[i, 1] = r1
            out[i, 2] = r0 * s + r2 * c
        else:
            out[i, 0] = r0 * c + r1 * s
            out[i, 1] = -r0 * s + r1 * c
            out[i, 2] = r2


def _rot_entry(axis: int, k: int, j: int, c: float, s: float) -> float:  # pragma: no cover - compiled
    """Entry (k, j) of Rot(axis, angle) as :func:`pipeline.core.arm.chain.axis_rotation` writes it (-s, not -1 * s)."""
    if k == axis or j == axis:
        return 1.0 if k == j else 0.0
    if k == j:
        return c
    return -s if k == (axis + 1) % 3 else s


def _rot_right_matmul(R: FloatArray, axis: int, angle: float, out: FloatArray) -> None:  # pragma: no cover - compiled
    """out = R @ Rot(axis, angle) rounded as numpy's ``R @ axis_rotation(axis, angle)`` (FMA).

    The full 3x3 product with the rotation's explicit 0, 1 and -s entries,
    summed over k = 0, 1, 2 with fused multiply-adds: the order of
    OpenBLAS's dgemm, which numpy's matmul calls. Same values as
    :func:`_rot_right` but for the rounding of one product per entry; the
    zero terms matter only for the sign of exact zeros.
    """
    c = np.cos(angle)
    s = np.sin(angle)
    for j in range(3):
        b0 = _rot_entry(axis, 0, j, c, s)
        b1 = _rot_entry(axis, 1, j, c, s)
        b2 = _rot_entry(axis, 2, j, c, s)
        for i in range(3):
            out[i, j] = _fma(R[i, 2], b2, _fma(R[i, 1], b1, R[i, 0] * b0))


# ----------------------------------------------------------------------------- kernel source (compiled per flavour)
# The name _rot_right and the other kernel functions' names are bound per flavour by _compile.


def _rotations(q: FloatArray, work: FloatArray) -> None:  # pragma: no cover - compiled
    """work[k] = rotation after the first k joints, shape (8, 3, 3), for q of shape (7,)."""
    for i in range(3):
        for j in range(3):
            work[0, i, j] = 1.0 if i == j else 0.0
    for k in range(7):
        _rot_right(work[k], _AXIS[k], q[k], work[k + 1])


def _joint_origins(work: FloatArray, l_ua: float, l_fa: float, t: FloatArray,
                   origins: FloatArray) -> None:  # pragma: no cover - compiled
    """Shoulder, elbow and wrist centres (3, 3) from the cumulative rotations."""
    for i in range(3):
        origins[0, i] = t[i]
        origins[1, i] = t[i] + l_ua * work[3, i, 1]
        origins[2, i] = origins[1, i] + l_fa * work[5, i, 1]


def _joint_axes(work: FloatArray, axes: FloatArray) -> None:  # pragma: no cover - compiled
    """World axis of each joint (7, 3): the rotation before it applied to its local axis."""
    for j in range(7):
        ax = _AXIS[j]
        axes[j, 0] = work[j, 0, ax]
        axes[j, 1] = work[j, 1, ax]
        axes[j, 2] = work[j, 2, ax]


def _lever_columns(axes: FloatArray, origins: FloatArray, origin_of: IntArray, p0: float, p1: float, p2: float,
                   n_joints: int, J: FloatArray, m: int) -> None:  # pragma: no cover - compiled
    """J[m, :, j] = a_j x (p - o_j) for the first ``n_joints`` joints (axis times lever arm).

    ``origins[origin_of[j]]`` is a point on joint j's axis; the other columns
    are left untouched (the caller keeps them zero).
    """
    for j in range(n_joints):
        o = origin_of[j]
        d0 = p0 - origins[o, 0]
        d1 = p1 - origins[o, 1]
        d2 = p2 - origins[o, 2]
        J[m, 0, j] = axes[j, 1] * d2 - axes[j, 2] * d1
        J[m, 1, j] = axes[j, 2] * d0 - axes[j, 0] * d2
        J[m, 2, j] = axes[j, 0] * d1 - axes[j, 1] * d0


def _arm_points(work: FloatArray, origins: FloatArray, l_h: float,
                points: FloatArray) -> None:  # pragma: no cover - compiled
    """Shoulder, elbow, wrist and hand centre (4, 3): the joint centres, then the hand."""
    for r in range(3):
        points[0, r] = origins[0, r]
        points[1, r] = origins[1, r]
        points[2, r] = origins[2, r]
        points[3, r] = origins[2, r] + l_h * work[7, r, 1]


def _arm_pose(q: FloatArray, l_ua: float, l_fa: float, l_h: float, t: FloatArray, work: FloatArray,
              origins: FloatArray, axes: FloatArray, points: FloatArray) -> None:  # pragma: no cover - compiled
    """Rotations, joint centres, joint axes and arm points (4, 3) of one pose into the workspaces."""
    _rotations(q, work)
    _joint_origins(work, l_ua, l_fa, t, origins)
    _joint_axes(work, axes)
    _arm_points(work, origins, l_h, points)


def _attached_points(q: FloatArray, seg: IntArray, local: FloatArray, l_ua: float, l_fa: float, t: FloatArray,
                     work: FloatArray, origins: FloatArray, axes: FloatArray, pos: FloatArray, J: FloatArray,
                     want_jac: bool) -> None:  # pragma: no cover - compiled
    """Points rigidly attached to segments (m, 3) and, if ``want_jac``, d points / dq (m, 3, 7) at one pose.

    Point m sits at ``local[m]`` in the frame of segment ``seg[m]`` (0 upper
    arm, 1 forearm, 2 hand) relative to the segment's proximal joint centre.
    Only the upstream joints' columns of ``J`` are written (the caller keeps
    the others zero). ``work`` (8, 3, 3), ``origins`` (3, 3) and ``axes``
    (7, 3) are workspaces, filled on return.
    """
    _rotations(q, work)
    _joint_origins(work, l_ua, l_fa, t, origins)
    _joint_axes(work, axes)
    for m in range(seg.shape[0]):
        g = seg[m]
        f = 3 + 2 * g  # index of the segment's frame in `work`, and the number of joints moving it
        l0, l1, l2 = local[m, 0], local[m, 1], local[m, 2]
        p0 = origins[g, 0] + work[f, 0, 0] * l0 + work[f, 0, 1] * l1 + work[f, 0, 2] * l2
        p1 = origins[g, 1] + work[f, 1, 0] * l0 + work[f, 1, 1] * l1 + work[f, 1, 2] * l2
        p2 = origins[g, 2] + work[f, 2, 0] * l0 + work[f, 2, 1] * l1 + work[f, 2, 2] * l2
        pos[m, 0] = p0
        pos[m, 1] = p1
        pos[m, 2] = p2
        if want_jac:
            _lever_columns(axes, origins, _JOINT_ORIGIN, p0, p1, p2, f, J, m)


def _attached_points_batch(q: FloatArray, seg: IntArray, local: FloatArray, l_ua: float, l_fa: float, t: FloatArray,
                           pos: FloatArray, J: FloatArray) -> None:  # pragma: no cover - compiled
    """:func:`_attached_points` for q (n, 7): pos (n, m, 3), J (n, m, 3, 7) zero-initialised."""
    work, origins, axes = workspace()
    for k in range(q.shape[0]):
        _attached_points(q[k], seg, local, l_ua, l_fa, t, work, origins, axes, pos[k], J[k], True)


def _pose_batch(q: FloatArray, l_ua: float, l_fa: float, l_h: float, t: FloatArray, points: FloatArray,
                frames: FloatArray, axes: FloatArray) -> None:  # pragma: no cover - compiled
    """Arm points (n, 4, 3), segment frames (n, 3, 3, 3) and joint axes (n, 7, 3) for q (n, 7)."""
    work, origins, _ = workspace()
    for k in range(q.shape[0]):
        _arm_pose(q[k], l_ua, l_fa, l_h, t, work, origins, axes[k], points[k])
        for s in range(3):
            for i in range(3):
                for j in range(3):
                    frames[k, s, i, j] = work[3 + 2 * s, i, j]


def _arm_points_jacobian_batch(q: FloatArray, l_ua: float, l_fa: float, l_h: float, t: FloatArray,
                               points: FloatArray, J: FloatArray) -> None:  # pragma: no cover - compiled
    """Arm points (n, 4, 3) and their Jacobians (n, 4, 3, 7), J zero-initialised."""
    work, origins, axes = workspace()
    for k in range(q.shape[0]):
        _arm_pose(q[k], l_ua, l_fa, l_h, t, work, origins, axes, points[k])
        for p in range(1, 4):  # elbow, wrist, hand: moved by the first 3, 5, 7 joints
            _lever_columns(axes, origins, _JOINT_ORIGIN, points[k, p, 0], points[k, p, 1], points[k, p, 2],
                           2 * p + 1, J[k], p)


def _lever_jacobian_batch(axes: FloatArray, origins: FloatArray, points: FloatArray, n_joints: int,
                          J: FloatArray) -> None:  # pragma: no cover - compiled
    """J[k, m, :, j] = a_kj x (p_km - o_kj), j < n_joints; axes, origins (n, 7, 3), points (n, m, 3)."""
    for k in range(points.shape[0]):
        for m in range(points.shape[1]):
            _lever_columns(axes[k], origins[k], _OWN_ORIGIN, points[k, m, 0], points[k, m, 1], points[k, m, 2],
                           n_joints, J[k], m)


@cached_njit
def workspace() -> tuple[FloatArray, FloatArray, FloatArray]:  # pragma: no cover - compiled
    """Workspaces of one pose: rotations ``work`` (8, 3, 3), joint centres (3, 3), joint axes (7, 3)."""
    return np.empty((8, 3, 3)), np.empty((3, 3)), np.empty((7, 3))


#: Kernel functions in dependency order, with their njit options beyond the flavour's.
_KERNEL_SOURCE: tuple[tuple[Callable[..., Any], dict[str, Any]], ...] = (
    (_rot_entry, {"inline": "always"}),
    (_rot_right, {"inline": "always"}),
    (_rotations, {}),
    (_joint_origins, {}),
    (_joint_axes, {"inline": "always"}),
    (_lever_columns, {"inline": "always"}),
    (_arm_points, {"inline": "always"}),
    (_arm_pose, {"inline": "always"}),
    (_attached_points, {}),
    (_attached_points_batch, {}),
    (_pose_batch, {}),
    (_arm_points_jacobian_batch, {}),
    (_lever_jacobian_batch, {}),
)


@dataclass(frozen=True)
class Kernel:
    """One compiled flavour of the kernel (see the module docstring).

    The attributes are numba dispatchers; call them from numpy with
    contiguous float64 arrays, or from other compiled code (bind the
    attribute to a module global first: numba resolves globals, not
    attributes of arbitrary objects).

    Attributes
    ----------
    rotations : (q (7,), work (8, 3, 3)) -> None
    joint_origins : (work, l_ua, l_fa, t (3,), origins (3, 3)) -> None
    attached_points : (q, seg (m,), local (m, 3), l_ua, l_fa, t, work, origins, axes (7, 3),
        pos (m, 3), J (m, 3, 7), want_jac) -> None
        Markers of one pose and their Jacobian (the EKF's inner loop).
    attached_points_batch : (q (n, 7), seg, local, l_ua, l_fa, t, pos (n, m, 3), J (n, m, 3, 7)) -> None
    pose_batch : (q (n, 7), l_ua, l_fa, l_h, t, points (n, 4, 3), frames (n, 3, 3, 3), axes (n, 7, 3)) -> None
    arm_points_jacobian_batch : (q (n, 7), l_ua, l_fa, l_h, t, points (n, 4, 3), J (n, 4, 3, 7)) -> None
    lever_jacobian_batch : (axes (n, 7, 3), origins (n, 7, 3), points (n, m, 3), n_joints, J (n, m, 3, 7)) -> None
    """

    name: str
    rotations: Callable[..., None]
    joint_origins: Callable[..., None]
    attached_points: Callable[..., None]
    attached_points_batch: Callable[..., None]
    pose_batch: Callable[..., None]
    arm_points_jacobian_batch: Callable[..., None]
    lever_jacobian_batch: Callable[..., None]


def _clone(func: Callable[..., Any], namespace: dict[str, Any], flavour: str) -> Callable[..., Any]:
    """``func`` with its globals replaced by ``namespace`` and a flavour-specific ``__qualname__``."""
    clone = types.FunctionType(func.__code__, namespace, func.__name__, func.__defaults__, func.__closure__)
    clone.__qualname__ = f"{func.__name__}_{flavour}"  # one numba cache file per flavour
    clone.__doc__ = func.__doc__
    return clone


def _compile(name: str, matmul: bool) -> Kernel:
    """Compile every function of :data:`_KERNEL_SOURCE` in one flavour (lazily, cached on disk).

    ``matmul`` binds ``_rot_right`` to :func:`_rot_right_matmul` (the FMA flavour).
    """
    namespace = dict(globals())
    compiled = {}
    for func, options in _KERNEL_SOURCE:
        source = _rot_right_matmul if (matmul and func is _rot_right) else func
        dispatcher = typed_njit(cache=True, **options)(_clone(source, namespace, name))
        namespace[func.__name__] = dispatcher  # calls inside the flavour resolve to the flavour
        compiled[func.__name__.lstrip("_")] = dispatcher
    return Kernel(name=name, **{f: compiled[f] for f in Kernel.__dataclass_fields__ if f != "name"})


#: Strict IEEE, every operation rounded: the EKF's and the planner's.
EXACT = _compile("exact", matmul=False)
#: Strict IEEE with numpy/BLAS's fused rotation composition: the numpy API's.
FMA = _compile("fma", matmul=True)


__all__ = [
    "EXACT",
    "FMA",
    "Kernel",
    "workspace",
]
