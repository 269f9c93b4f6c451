"""The analytical stability report of super-twisting gains: every condition of :mod:`.certificates` with its margin
and reference, for the classic law (``lam = -1/2``) and, marked not applicable, for ISTSMC exponents; with
``implicit=True`` also the proper implicit discretisation's condition (:mod:`.implicit`, Seeber & Andritsch 2025)."""

from __future__ import annotations

import math
from typing import NamedTuple

from .certificates import (
    _DERIVED,
    LEVANT_1998,
    SEEBER_HORN_2017,
    _check_st_gains,
    levant_1998_condition,
    levant_1998_gains,
    levant_1998_setting,
    seeber_horn_2017,
    worst_case_contraction,
    worst_case_critical_k1,
)
from .implicit import SEEBER_ANDRITSCH_2025, implicit_st_accuracy, seeber_andritsch_2025_implicit

__all__ = ["STCondition", "STStabilityReport", "st_stability_report"]


class STCondition(NamedTuple):
    """One analytical check of a gain set.

    Attributes:
        name: machine name (the JSON key), e.g. ``"seeber_horn_2017"``.
        holds: True / False, or None where the condition does not apply (ISTSMC exponent).
        kind: ``"sufficient"``, ``"necessary"``, ``"necessary and sufficient (derived)"`` or ``"setting"``.
        statement: the inequality, in the notation of the canonical ST.
        margin: human-readable margins (ratios to the thresholds), or why it does not apply.
        reference: the literature it is taken from.
    """

    name: str
    holds: bool | None
    kind: str
    statement: str
    margin: str
    reference: str


class STStabilityReport(NamedTuple):
    """Analytical stability report of super-twisting gains against a perturbation-rate bound ``L``.

    Attributes:
        k1, k2, L: the gains and the bound ``|d phi/dt| <= L`` (same units as the canonical ST).
        lam: the reaching-law exponent (-1/2: classic ST/STSMC; (-1/2, 0): ISTSMC).
        applicable: whether the super-twisting conditions cover this law (``lam == -1/2``).
        certified: True iff applicable and a published sufficient condition holds (Seeber–Horn 2017 or Levant 1998;
            with ``implicit``: Seeber–Andritsch 2025, eq. 15).
        conditions: the individual checks (:class:`STCondition`).
        notes: what applies and what does not.
        implicit: whether the report is for the proper implicit discretisation (:func:`stjax.implicit_st_step`).
        T: the implicit law's sampling period [s] (``None``: not given), for its accuracy ``L T^2``.
    """

    k1: float
    k2: float
    L: float
    lam: float
    applicable: bool
    certified: bool
    conditions: tuple
    notes: str
    implicit: bool = False
    T: float | None = None

    def condition(self, name: str) -> STCondition:
        for c in self.conditions:
            if c.name == name:
                return c
        raise KeyError(f"no condition {name!r}; have {[c.name for c in self.conditions]}")

    def as_dict(self) -> dict:
        """A JSON-ready dict: one boolean per condition (False where not applicable) plus the details."""
        d = {"k1": self.k1, "k2": self.k2, "L": self.L, "lam": self.lam, "applicable": self.applicable,
             "certified": self.certified}
        if self.implicit:
            d["implicit"], d["T"] = True, self.T
        for c in self.conditions:
            d[c.name] = bool(c.holds) if c.holds is not None else False
        d["conditions"] = {
            c.name: {"holds": c.holds,
                     "status": "not applicable" if c.holds is None else ("holds" if c.holds else "fails"),
                     "kind": c.kind, "statement": c.statement, "margin": c.margin, "reference": c.reference}
            for c in self.conditions
        }
        d["notes"] = self.notes
        return d

    def __str__(self) -> str:
        law = "classic super-twisting" if self.applicable else "ISTSMC (generalised super-twisting)"
        lines = [
            f"k1 = {self.k1:g}, k2 = {self.k2:g}, L = {self.L:g}  (k1/sqrt(L) = {self.k1 / math.sqrt(self.L):.4g}, "
            f"k2/L = {self.k2 / self.L:.4g}), exponent lam = {self.lam:g} ({law})"
        ]
        for c in self.conditions:
            tag = "n/a  " if c.holds is None else ("holds" if c.holds else "FAILS")
            lines.append(f"  [{tag}] {c.name} ({c.kind}): {c.statement}")
            lines.append(f"          {c.margin}")
            lines.append(f"          ref: {c.reference}")
        if self.certified and self.implicit:
            bound = "" if self.T is None else f" = {self.L * self.T ** 2:.4g}"
            verdict = (f"yes -- the implicit law reaches |sigma| <= L T^2{bound} in finitely many steps for every "
                       "|d phi/dt| <= L")
        elif self.certified:
            verdict = "yes -- finite-time stable for every |d phi/dt| <= L"
        elif self.applicable:
            verdict = "no"
        else:
            verdict = "not applicable (no super-twisting certificate for lam != -1/2)"
        lines.append("certificate: " + verdict)
        lines.append(self.notes)
        return "\n".join(lines)


def _pct(x):
    return f"{100 * x:+.2f} %"


# The super-twisting conditions in report order: name, kind, statement, reference.
_ST_CONDITIONS = (
    ("seeber_horn_2017", "sufficient", "k1 > sqrt(k2 + L) and k2 > L", SEEBER_HORN_2017),
    ("levant_1998_condition", "sufficient", "k2 > L and k1^2 >= 4 L (k2 + L) / (k2 - L)", LEVANT_1998),
    ("levant_1998_setting", "setting", "(k1, k2) = (1.5 sqrt(L), 1.1 L) within 2 %", LEVANT_1998),
    ("k2_greater_than_L", "necessary", "k2 > L", "standard (phi = L sign(sigma))"),
    ("worst_case_contraction", "necessary and sufficient (derived)",
     "r(k1/sqrt(L), k2/L) < 1 under phi = L sign(dsigma/dt), i.e. k1 > k1_crit(k2)", _DERIVED),
)


def _st_conditions(holds, margins) -> tuple:
    """The super-twisting conditions (:data:`_ST_CONDITIONS`) with their outcomes and margins, in report order."""
    return tuple(STCondition(name, h, kind, statement, m, reference)
                 for (name, kind, statement, reference), h, m in zip(_ST_CONDITIONS, holds, margins, strict=True))


def st_stability_report(k1, k2, L, lam=-0.5, *, implicit=False, T=None) -> STStabilityReport:
    """Check super-twisting gains ``(k1, k2)`` against the perturbation bound ``L``; see :class:`STStabilityReport`.

    For ``lam = -1/2`` (the arm paper's ST, the exoskeleton paper's STSMC) the checks are: Seeber & Horn (2017)
    (the arm paper's Theorem 1, sufficient), Levant (1998) (sufficient), Levant's setting (identification only),
    ``k2 > L`` (necessary) and the worst-case contraction ratio (necessary and sufficient, derived here).

    For ``lam`` in ``(-1/2, 0)`` (ISTSMC, exoskeleton paper eqs. 8–9, ``dz/dt = -k2 |s|^(1+2 lam) sign(s)``) none of
    them applies: ``dz/dt`` vanishes at ``s = 0``, so the integral term cannot cancel a perturbation whose derivative
    stays away from zero and exact finite-time convergence under ``|phi| <= L`` is impossible; what holds is
    (i) global finite-time stability of the *unperturbed* law for every ``k1, k2 > 0`` (``V = k2 |s|^(2+2 lam)/(2+2 lam)
    + z^2/2`` has ``dV/dt = -k1 k2 |s|^(2+3 lam) <= 0``; LaSalle plus homogeneity of negative degree ``lam``) and
    (ii) at best ultimate boundedness under perturbations. The report marks every ST condition "not applicable" and
    never certifies.

    ``implicit=True`` reports on the proper implicit discretisation (:func:`stjax.implicit_st_step`, Seeber &
    Andritsch 2025; ``lam`` must be -1/2): the conditions above are listed, followed by
    ``"seeber_andritsch_2025_implicit"`` (eq. 15: ``k2 > L`` and ``k1 > sqrt(k2 + L)``, sufficient for
    ``|sigma| <= L T^2`` after finitely many steps), which alone decides ``certified``. ``T`` (the sampling period,
    implicit only) adds the bound ``L T^2`` to its margin.

    Raises ``ValueError`` for non-positive gains or ``L``, for ``lam`` outside ``[-1/2, 0)``, for ``implicit`` with
    ``lam != -1/2`` and for ``T`` without ``implicit`` or not positive.
    """
    _check_st_gains(k1, k2, L, "st_stability_report")
    k1, k2, L, lam = float(k1), float(k2), float(L), float(lam)
    if not (-0.5 <= lam < 0.0):
        raise ValueError(
            f"st_stability_report: the exponent `lam` must be -0.5 (classic super-twisting) or lie in (-0.5, 0) "
            f"(ISTSMC), got {lam}."
        )
    classic = lam == -0.5
    if implicit and not classic:
        raise ValueError(f"st_stability_report: the implicit law (implicit=True) is the classic super-twisting; "
                         f"`lam` must be -0.5, got {lam}.")
    if T is not None and not (implicit and math.isfinite(float(T)) and float(T) > 0):
        raise ValueError(f"st_stability_report: `T` is the implicit law's sampling period, a positive number with "
                         f"implicit=True; got T = {T!r}, implicit = {implicit!r}.")
    if not classic:
        na = (f"not applicable: lam = {lam:g} != -1/2 (ISTSMC); dz/dt = -k2 |s|^{1 + 2 * lam:g} sign(s) vanishes at "
              f"s = 0, so no finite-time rejection of |d phi/dt| <= L")
        conds = _st_conditions([None] * len(_ST_CONDITIONS), [na] * len(_ST_CONDITIONS)) + (
            STCondition(
                "unperturbed_finite_time", k1 > 0 and k2 > 0, "sufficient for phi = 0 only",
                "k1 > 0 and k2 > 0",
                "V = k2|s|^(2+2lam)/(2+2lam) + z^2/2, dV/dt = -k1 k2 |s|^(2+3lam); holds for any positive gains",
                "Lyapunov function above + homogeneity of negative degree (Bhat & Bernstein 2005, Math. Control "
                "Signals Systems 17:101-127); the law is Zhang, Zhang & Sun, Actuators 12(1):32, 2023",
            ),
        )
        notes = ("ISTSMC: the super-twisting certificates (Seeber-Horn 2017, Levant 1998) cover only lam = -1/2; "
                 "for this law only the unperturbed loop is certified (finite-time, any k1, k2 > 0); "
                 "under a perturbation expect a bounded residual, not exact convergence.")
        return STStabilityReport(k1, k2, L, lam, False, False, conds, notes)

    sq = math.sqrt(k2 + L)
    sh = bool(seeber_horn_2017(k1, k2, L))
    sh_m = f"k1 / sqrt(k2 + L) = {k1 / sq:.4f} ({_pct(k1 / sq - 1)}), k2 / L = {k2 / L:.4f} ({_pct(k2 / L - 1)})"
    lv = bool(levant_1998_condition(k1, k2, L))
    if k2 > L:
        k1_lv = math.sqrt(4 * L * (k2 + L) / (k2 - L))
        lv_m = f"k1 / sqrt(4L(k2+L)/(k2-L)) = {k1 / k1_lv:.4f} ({_pct(k1 / k1_lv - 1)}), k2 / L = {k2 / L:.4f}"
    else:
        lv_m = f"k2 / L = {k2 / L:.4f} <= 1"
    k1_l, k2_l = (float(v) for v in levant_1998_gains(L))
    st = bool(levant_1998_setting(k1, k2, L))
    st_m = (f"k1 / (1.5 sqrt(L)) = {k1 / k1_l:.4f} ({_pct(k1 / k1_l - 1)}), "
            f"k2 / (1.1 L) = {k2 / k2_l:.4f} ({_pct(k2 / k2_l - 1)})")
    nec = k2 > L
    nec_m = f"k2 / L = {k2 / L:.4f} ({_pct(k2 / L - 1)})"
    r = worst_case_contraction(k1, k2, L)
    if nec:
        kc = worst_case_critical_k1(k2, L)
        wc_m = (f"r = {r:.4f} per half-revolution; k1 / k1_crit = {k1 / kc:.4f} ({_pct(k1 / kc - 1)}), "
                f"k1_crit = {kc:.5g}")
    else:
        wc_m = "k2 <= L: no k1 converges"
    conds = _st_conditions((sh, lv, st, nec, bool(r < 1)), (sh_m, lv_m, st_m, nec_m, wc_m))
    certified = sh or lv
    notes = ("classic super-twisting: the certificate is Seeber-Horn 2017 or Levant 1998 (both sufficient); "
             "the worst-case contraction is this library's derivation, reported for the margin to the true boundary.")
    if not certified and r < 1:
        notes += (" These gains converge by the worst-case analysis but no published sufficient condition "
                  "certifies them.")
    if not implicit:
        return STStabilityReport(k1, k2, L, lam, True, certified, conds, notes)
    T = None if T is None else float(T)
    sa = bool(seeber_andritsch_2025_implicit(k1, k2, L))
    sa_m = sh_m + ("" if T is None else f"; accuracy L T^2 = {float(implicit_st_accuracy(L, T)):.4g} at T = {T:g} s")
    conds = conds + (STCondition(
        "seeber_andritsch_2025_implicit", sa, "sufficient",
        "k2 > L and k1 > sqrt(k2 + L) (implicit law: |sigma| <= L T^2 after finitely many steps)", sa_m,
        SEEBER_ANDRITSCH_2025),)
    notes = ("proper implicit super-twisting (discrete time): the certificate is Seeber-Andritsch 2025 eq. 15 (the "
             "same inequality as Seeber-Horn 2017, a discrete-time guarantee for every sampling period); the other "
             "conditions are the continuous-time law's, listed for comparison. The conditioned (saturated) form's "
             "conditions (eq. 19) were not recovered.")
    return STStabilityReport(k1, k2, L, lam, True, sa, conds, notes, True, T)
