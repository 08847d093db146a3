"""Vibration modes of the linear model: natural frequencies, damping ratios and labels.

Natural frequencies are the undamped ones, of ``K phi = w^2 M phi`` (``scipy.linalg.eigh``,
``phi`` mass-normalised). Damping comes from the damped eigenproblem
``(lambda^2 M + lambda C + K) psi = 0`` (the eigenvalues of ``A_c``): each undamped mode is
matched to its damped poles by mode shape, the mass-weighted modal assurance criterion
``MAC = |phi^T M psi|^2 / ((phi^T M phi)(psi^H M psi))``. An underdamped mode has a complex
pair, ``zeta = -Re(lambda) / |lambda|``; an overdamped one two real poles ``lambda_1,2``,
``zeta = -(lambda_1 + lambda_2) / (2 sqrt(lambda_1 lambda_2)) >= 1`` (the ratio of the
second-order factor ``s^2 + 2 zeta w s + w^2`` they make).

Labels come from the undamped shape: the kind of motion holding most of the kinetic energy
``m_i phi_i^2`` (``car body bounce``, ``bogie pitch``, ``axle box bounce``, ``rail bounce``),
then how its bodies move together: ``sides`` (left and right of a wheelset), ``bogie's
wheelsets`` (the two under one bogie), ``bogies`` (front and rear), each ``in phase`` or
``opposed``; or the one body that holds >= 60 % of it (``bogie 1 pitch``). Equal modes (same
kind, frequencies within 1e-4) share one label: identical bodies make repeated eigenvalues
whose eigenvectors are an arbitrary mix, so only what all of them have in common is named.
"""
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
import scipy.linalg as sla

from .linear import SecondOrderModel
from .vehicle import SIDES

EQUAL_RELATIVE = 1e-4        # frequencies this close (relative) and of one kind: equal modes
SINGLE_BODY_SHARE = 0.6      # one body holding this much of its kind's energy names the mode
_PHASE = 0.5                 # |parity| above this: in phase / opposed; below: mixed, not named


@dataclass(frozen=True)
class Mode:
    """One mode: undamped natural frequency, damping ratio, label; overdamped ones marked.

    ``real_poles_hz`` are ``|lambda_1,2| / 2 pi`` of an overdamped mode's two real poles;
    ``match_mac`` how well its damped poles' shapes match it (see :func:`match_poles`).
    """

    frequency_hz: float
    damping_ratio: float
    label: str
    overdamped: bool = False
    real_poles_hz: Tuple[float, ...] = ()
    match_mac: float = 1.0


def undamped_modes(model: SecondOrderModel) -> Tuple[np.ndarray, np.ndarray]:
    """Return the natural angular frequencies (rad/s, ascending) and mass-normalised shapes."""
    w2, phi = sla.eigh(model.K, model.M)
    return np.sqrt(np.maximum(w2, 0.0)), phi


def damped_poles(model: SecondOrderModel) -> Tuple[np.ndarray, np.ndarray]:
    """Return the eigenvalues ``lambda`` (2n,) of ``A_c`` and their displacement parts (n, 2n)."""
    n = model.n_dof
    m_inv_k = np.linalg.solve(model.M, model.K)
    m_inv_c = np.linalg.solve(model.M, model.C)
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-m_inv_k, -m_inv_c]])
    values, vectors = np.linalg.eig(A)
    return values, vectors[:n]


def _mac(phi: np.ndarray, psi: np.ndarray, masses: np.ndarray) -> np.ndarray:
    """Mass-weighted MAC (n_psi, n_phi) between damped shapes ``psi`` and undamped ``phi``."""
    cross = np.abs(psi.conj().T @ (masses[:, None] * phi)) ** 2
    norm_psi = np.einsum('ik,i,ik->k', psi.conj(), masses, psi).real
    norm_phi = np.einsum('ik,i,ik->k', phi, masses, phi)
    return cross / np.outer(norm_psi, norm_phi)


def _conjugates(values: np.ndarray) -> Dict[int, int]:
    """Map each complex pole with ``Im > 0`` to the index of its conjugate."""
    scale = np.maximum(np.abs(values), 1e-12)
    real = np.abs(values.imag) <= 1e-9 * scale
    lower = np.flatnonzero(~real & (values.imag < 0))
    return {int(i): int(lower[np.argmin(np.abs(values[lower] - values[i].conj()))])
            for i in np.flatnonzero(~real & (values.imag > 0))}


def _reunite(owner: np.ndarray, pairs: Dict[int, int], cost: np.ndarray) -> None:
    """Put the two poles of every complex pair into one mode (``owner``: pole -> mode).

    A pair split over modes ``a`` and ``b`` moves whole into the cheaper of the two, and the
    pole it displaces goes to the other one; no pair already together is split by it.
    """
    changed = True
    while changed:
        changed = False
        for i, j in pairs.items():
            a, b = owner[i], owner[j]
            if a == b:
                continue
            x = next(k for k in np.flatnonzero(owner == a) if k != i)
            y = next(k for k in np.flatnonzero(owner == b) if k != j)
            if cost[j, a] + cost[x, b] <= cost[i, b] + cost[y, a]:
                owner[j], owner[x] = a, b
            else:
                owner[i], owner[y] = b, a
            changed = True


def match_poles(model: SecondOrderModel, w_rad_s: np.ndarray, phi: np.ndarray,
                groups: Optional[List[List[int]]] = None):
    """Give each undamped mode two damped poles by shape; return them and the match quality.

    An assignment of the 2n poles to two slots per mode maximises the summed MAC (frequency
    proximity breaking the ties of repeated modes), then complex pairs are reunited. A mode
    gets ``(lambda,)`` (the pair's ``Im > 0`` pole) or two real poles. For a group of equal
    modes (``groups``) the MAC is with the group's subspace (the sum over its M-orthonormal
    shapes), since their eigenvectors are any mix. The quality (n,) is the smaller MAC of a
    mode's poles: near 1 when the damped mode has the undamped shape, low where heavy damping
    couples modes (then no undamped mode has exactly two poles of its own).
    """
    values, psi = damped_poles(model)
    single = _mac(phi, psi, np.diag(model.M))                   # (2n poles, n modes)
    mac = single.copy()
    for group in groups or []:
        mac[:, group] = single[:, group].sum(axis=1, keepdims=True)
    complex_pole = np.abs(values.imag) > 1e-9 * np.maximum(np.abs(values), 1e-12)
    proximity = np.abs(np.log(np.maximum(np.abs(values), 1e-12)[:, None]
                              / np.maximum(w_rad_s, 1e-12)[None, :]))
    cost = 1.0 - mac + 0.1 * np.where(complex_pole[:, None], proximity, 0.0)
    slots = np.repeat(np.arange(len(w_rad_s)), 2)
    from scipy.optimize import linear_sum_assignment   # only the model summary needs it
    rows, cols = linear_sum_assignment(cost[:, slots])
    owner = np.empty(len(values), dtype=int)
    owner[rows] = slots[cols]
    _reunite(owner, _conjugates(values), cost)
    poles, quality = [], np.empty(len(w_rad_s))
    for mode in range(len(w_rad_s)):
        mine = np.flatnonzero(owner == mode)
        quality[mode] = mac[mine, mode].min()
        if complex_pole[mine].all():
            poles.append((complex(values[mine[np.argmax(values[mine].imag)]]),))
        else:
            poles.append(tuple(complex(values[k].real) for k in mine))
    return poles, quality


def damping_ratio(poles: Sequence[complex]) -> float:
    """Return the damping ratio of a mode from its poles: one of a complex pair, or two reals."""
    if len(poles) == 1:
        magnitude = abs(poles[0])
        return -poles[0].real / magnitude if magnitude else 1.0
    l1, l2 = (p.real for p in poles)
    product = l1 * l2
    return -(l1 + l2) / (2.0 * np.sqrt(product)) if product > 0 else float('inf')


def modes(model: SecondOrderModel) -> List[Mode]:
    """Return the modes of ``model`` by undamped natural frequency, with zeta and labels."""
    w_rad_s, phi = undamped_modes(model)
    masses = np.diag(model.M)
    described = [_describe(model.dof_names, masses, phi[:, i]) for i in range(len(w_rad_s))]
    groups = _equal_groups(w_rad_s, [kind for kind, _, _ in described])
    labels = mode_labels(groups, described)
    poles, quality = match_poles(model, w_rad_s, phi, groups)
    out = []
    for w, label, mine, match in zip(w_rad_s, labels, poles, quality):
        overdamped = len(mine) == 2
        out.append(Mode(
            frequency_hz=float(w / (2 * np.pi)), damping_ratio=float(damping_ratio(mine)),
            label=label, overdamped=overdamped,
            real_poles_hz=tuple(sorted(abs(p.real) / (2 * np.pi) for p in mine))
            if overdamped else (), match_mac=float(match)))
    return out


# ------------------------------------------------------------------ labels
def _kind(name: str) -> str:
    """Kind of motion of a DOF: its name without body numbers and sides (+ ``bounce``)."""
    words = [w for w in name.split() if not w.isdigit() and w not in SIDES]
    kind = ' '.join(words)
    return kind if kind.endswith(('bounce', 'pitch', 'roll')) else kind + ' bounce'


def _position(name: str) -> Tuple[int, str]:
    """Body number (bogie or wheelset) and side ('' for a body without sides) of a DOF."""
    numbers = [int(w) for w in name.split() if w.isdigit()]
    sides = [w for w in name.split() if w in SIDES]
    return (numbers[0] if numbers else 0), (sides[0] if sides else '')


def _parity(a: np.ndarray, b: np.ndarray) -> float:
    """How ``a`` and ``b`` move together: +1 in phase, -1 opposed, ~0 unrelated or still."""
    power = 0.5 * float(np.sum(a ** 2 + b ** 2))
    return float(np.sum(a * b)) / power if power > 0 else 0.0


def _pairings(shape: Dict[Tuple[int, str], float]) -> Dict[str, float]:
    """Parities of one kind's motion: sides, the two wheelsets of a bogie, the two bogies."""
    out = {}
    bodies = sorted({number for number, _ in shape})
    sided = any(side for _, side in shape)
    if sided:
        left = np.array([shape.get((j, SIDES[0]), 0.0) for j in bodies])
        right = np.array([shape.get((j, SIDES[1]), 0.0) for j in bodies])
        out['sides'] = _parity(left, right)
        together = left + right if out['sides'] >= 0 else left - right
        per_body = dict(zip(bodies, together))
    else:
        per_body = {number: value for (number, _), value in shape.items()}
    if len(per_body) == 4:          # wheelsets 1, 2 under bogie 1 and 3, 4 under bogie 2
        v = [per_body[j] for j in sorted(per_body)]
        out["bogie's wheelsets"] = _parity(np.array([v[0], v[2]]), np.array([v[1], v[3]]))
        first = v[0] + v[1] if out["bogie's wheelsets"] >= 0 else v[0] - v[1]
        second = v[2] + v[3] if out["bogie's wheelsets"] >= 0 else v[2] - v[3]
        out['bogies'] = _parity(np.array([first]), np.array([second]))
    elif len(per_body) == 2:
        v = [per_body[j] for j in sorted(per_body)]
        out['bogies'] = _parity(np.array([v[0]]), np.array([v[1]]))
    return out


def _describe(names: Sequence[str], masses: np.ndarray, shape: np.ndarray):
    """Return the dominant kind, its parities and the name of a dominating body (or None)."""
    kinds = [_kind(name) for name in names]
    energy = masses * shape ** 2
    totals: Dict[str, float] = {}
    for kind, e in zip(kinds, energy):
        totals[kind] = totals.get(kind, 0.0) + e
    kind = max(totals, key=totals.get)
    members = [i for i, k in enumerate(kinds) if k == kind]
    best = max(members, key=lambda i: energy[i])
    single = None
    if len(members) > 1 and energy[best] >= SINGLE_BODY_SHARE * totals[kind]:
        name = names[best]
        single = name if name.endswith(('bounce', 'pitch', 'roll')) else f'{name} bounce'
    # Bodies of one kind are identical (one mass): their displacements compare directly.
    shape_by_position = {_position(names[i]): shape[i] for i in members}
    return kind, _pairings(shape_by_position) if len(members) > 1 else {}, single


def _qualifiers(parities: Sequence[Dict[str, float]]) -> List[str]:
    """Name the pairings all modes of a group agree on: ``sides in phase``, ``bogies opposed``."""
    out = []
    for key in ('sides', "bogie's wheelsets", 'bogies'):
        values = [p.get(key, 0.0) for p in parities]
        if all(v > _PHASE for v in values):
            out.append(f'{key} in phase')
        elif all(v < -_PHASE for v in values):
            out.append(f'{key} opposed')
    return out


def _equal_groups(w_rad_s: np.ndarray, kinds: Sequence[str]) -> List[List[int]]:
    """Split the (ascending) modes into groups of equal ones: one kind, equal frequencies."""
    groups: List[List[int]] = []
    for i, w in enumerate(w_rad_s):
        if groups and kinds[groups[-1][-1]] == kinds[i] and \
                w - w_rad_s[groups[-1][-1]] <= EQUAL_RELATIVE * max(w, 1e-12):
            groups[-1].append(i)
        else:
            groups.append([i])
    return groups


def mode_labels(groups: List[List[int]], described: Sequence[tuple]) -> List[str]:
    """Label every mode from :func:`_describe`; equal modes share a label, others never do."""
    labels = [''] * len(described)
    group_labels = []
    for group in groups:
        single = described[group[0]][2] if len(group) == 1 else None
        label = single or ', '.join([described[group[0]][0]]
                                    + _qualifiers([described[i][1] for i in group]))
        group_labels.append((group, label))
    counts: Dict[str, int] = {}
    for _, label in group_labels:
        counts[label] = counts.get(label, 0) + 1
    seen: Dict[str, int] = {}
    for group, label in group_labels:
        if counts[label] > 1:           # different modes alike in every named way: number them
            seen[label] = seen.get(label, 0) + 1
            label = f'{label} #{seen[label]}'
        for i in group:
            labels[i] = label
    return labels
