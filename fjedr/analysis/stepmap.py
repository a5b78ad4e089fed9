"""The implemented discrete controller step, linearised: finite differences through get_state/set_state.

The step at sample k maps (controller state c_k, measured y_k) to (c_{k+1}, unclipped u_k).
:func:`discrete_controller_jacobian` linearises that map; :func:`reduce_weight_modes` removes
the FAT weight directions that are decoupled at frozen time (see :mod:`fjedr.analysis.models`).
"""
from __future__ import annotations

import numpy as np

from .models import controller_kind


_NOT_STATE = frozenset({"last", "ts", "kind", "version"})


def flatten_state(state: dict, exclude=()) -> tuple[np.ndarray, list]:
    """Float leaves of a JSON-safe controller state as one vector.

    Keys in ``_NOT_STATE`` (diagnostics, sample time, tags) and in ``exclude`` are
    skipped, as are ints, bools and strings (counters, flags).  Returns the vector
    and a spec ``[(path, shape), ...]`` for :func:`_unflatten_into`.
    """
    vals, spec = [], []

    def walk(node, path):
        if isinstance(node, dict):
            for k in node:
                if k in _NOT_STATE or k in exclude:
                    continue
                walk(node[k], path + (k,))
        elif isinstance(node, (list, float)) and not isinstance(node, bool):
            a = np.asarray(node)
            if a.dtype.kind == "f" and a.size:
                spec.append((path, a.shape))
                vals.append(a.ravel())

    walk(state, ())
    return (np.concatenate(vals) if vals else np.zeros(0)), spec


def _unflatten_into(state: dict, spec, vec) -> dict:
    """A copy of ``state`` with the leaves of ``spec`` replaced by the entries of ``vec``.

    Only the dicts on the way to a replaced leaf are copied; other values are shared
    with ``state`` (set_state implementations copy what they keep).
    """
    out = dict(state)
    i = 0
    for path, shape in spec:
        size = int(np.prod(shape)) if shape else 1
        chunk = vec[i:i + size]
        i += size
        node = out
        for k in path[:-1]:
            if node[k] is (state_node := _get_path(state, path[:path.index(k) + 1])):
                node[k] = dict(state_node)
            node = node[k]
        node[path[-1]] = chunk.reshape(shape).tolist() if shape else float(chunk[0])
    return out


def _get_path(d, path):
    for k in path:
        d = d[k]
    return d


def _spec_slices(spec, key):
    """Index range of key ``key`` (first path element) in a flattened state."""
    i = 0
    for path, shape in spec:
        size = int(np.prod(shape)) if shape else 1
        if path[0] == key:
            return slice(i, i + size)
        i += size
    return None


def discrete_controller_jacobian(ctrl, state: dict, t: float, theta, theta_m, dtheta=None,
                                 weights: str = "frozen", eps: float = 1e-6):
    """Linearise the implemented discrete step map by central differences.

    The step at sample time ``t`` maps (controller state c_k, measured y_k) to
    (unclipped command u_k, state c_{k+1})::

        c_{k+1} = F_c c_k + F_y y_k,   u_k = H_c c_k + H_y y_k

    with y = [theta, theta_m] (+ dtheta if the controller takes it).  Each
    evaluation restores ``state`` with ``set_state`` on the controller and calls
    ``step``; the controller is left in ``state`` afterwards.  For FAT with
    ``weights="frozen"`` the weights are held at their value in ``state`` (not
    part of c).  Steps are ``eps * max(1, |value|)``.

    Returns
    -------
    dict with F_c, F_y, H_c, H_y (arrays), ``spec`` (state layout), ``c0``,
    ``u0`` (unclipped command at the point) and ``W_slice`` (weights in c, or None).
    """
    kind = controller_kind(ctrl)
    n = ctrl.n
    exclude = ("W",) if (kind == "fat" and weights == "frozen") else ()
    c0, spec = flatten_state(state, exclude)
    takes_dtheta = kind == "fat" and ctrl.params.velocity == "measured"
    y0 = np.concatenate([np.asarray(theta, float), np.asarray(theta_m, float)]
                        + ([np.asarray(dtheta, float)] if takes_dtheta else []))

    def f(c, y):
        ctrl.set_state(_unflatten_into(state, spec, c))
        ctrl.step(t, y[:n], y[n:2 * n], dtheta=y[2 * n:3 * n] if takes_dtheta else None)
        u = np.array(ctrl.diagnostics()["u_unsat"], float)
        c_next, _ = flatten_state(ctrl.get_state(), exclude)
        return np.concatenate((c_next, u))

    base = f(c0, y0)
    nc = c0.size
    cols_c, cols_y = [], []
    for j in range(nc):
        h = eps * max(1.0, abs(c0[j]))
        d = np.zeros(nc)
        d[j] = h
        cols_c.append((f(c0 + d, y0) - f(c0 - d, y0)) / (2 * h))
    for j in range(y0.size):
        h = eps * max(1.0, abs(y0[j]))
        d = np.zeros(y0.size)
        d[j] = h
        cols_y.append((f(c0, y0 + d) - f(c0, y0 - d)) / (2 * h))
    ctrl.set_state(state)
    Jc = np.array(cols_c).T.reshape(nc + n, nc)
    Jy = np.array(cols_y).T
    return {"F_c": Jc[:nc], "F_y": Jy[:nc], "H_c": Jc[nc:], "H_y": Jy[nc:], "c0": c0, "u0": base[nc:],
            "spec": spec, "W_slice": _spec_slices(spec, "W") if not exclude and kind == "fat" else None}


def _null_basis_transform(size: int, w_slice: slice, z: np.ndarray):
    """Orthogonal T and the kept columns: weight rows -> [z/|z|, orthonormal complement]."""
    beta = z.size
    zn = z / np.linalg.norm(z)
    # Householder-free orthonormal completion of zn
    Q, _ = np.linalg.qr(np.column_stack([zn, np.eye(beta)]))
    Q = Q[:, :beta]
    Q[:, 0] = zn  # fix the sign so the first column is +z/|z|
    T = np.eye(size)
    keep = np.ones(size, bool)
    for start in range(w_slice.start, w_slice.stop, beta):
        T[start:start + beta, start:start + beta] = Q
        keep[start + 1:start + beta] = False
    return T, keep


def reduce_weight_modes(A, B, C, w_slice: slice | None, z, D=None):
    """Remove the decoupled weight modes of a FAT realisation at frozen time.

    Every weight row W[j, c, :] enters the loop only through W[j, c, :] @ z(t), and
    its rate has the form z * (signal) + (sigma/q) W[j, c, :]: the beta - 1
    components orthogonal to z(t) are neither controllable nor observable and
    evolve alone.  An orthogonal change of basis per row ([z/|z|, complement])
    makes this block-diagonal; the function returns the realisation without them
    and the eigenvalues of the removed block.

    Parameters
    ----------
    A, B, C : arrays of a state-space realisation (B, C may be None)
    w_slice : slice of the weight states in the state vector (None: nothing to do)
    z : (beta,) basis at the frozen time

    Returns
    -------
    A_r, B_r, C_r, D, removed_eigs
    """
    if w_slice is None:
        return A, B, C, D, np.zeros(0)
    T, keep = _null_basis_transform(A.shape[0], w_slice, np.asarray(z, float))
    At = T.T @ A @ T
    removed = np.diag(At)[~keep].copy()
    Ar = At[np.ix_(keep, keep)]
    Br = None if B is None else (T.T @ B)[keep]
    Cr = None if C is None else (C @ T)[:, keep]
    return Ar, Br, Cr, D, removed
