"""Certifying given gains in P alone: an SDP with ``n x n`` blocks.

The paper's SDPs (17)-(25) search gains and Lyapunov matrices jointly in ``W = P^{-1}``,
``Y = K W``, with blocks of size ``2n + rank(Q) + m`` per pair. When the gains ``K_i`` (and
offsets ``b_i``) are fixed, the decrease condition (16) is *linear in P*, so a certificate
needs only ``n x n`` blocks (``(n + 1) x (n + 1)`` with the S-procedure term of (9)):

* :func:`certify_gains` solves, for given gains, the P-only SDP (docs/math.md, (G1)-(G3)):
  for every pair ``(i, j)`` in ``S``,
  ``A_cl,i' P_j A_cl,i - P_i + Q_i + K_i' R_i K_i <= 0`` (16), or, for a pair whose mode
  needs the S-procedure (an affine mode or law), the ``[x; 1]`` matrix of (15) minus
  ``lambda_ijp`` times each slab matrix of :mod:`pwaqr_drake.model.cells`; ``P_i >= 0``; the
  objective is ``sum_i trace(P_i)`` or, given ``x0``, the bound ``x0' P_{i(x0)} x0`` (14).
  The optimum is the tightest PWQ bound for *these* gains; the result is always checked by
  :func:`pwaqr_drake.analysis.certificate.certify`.
* :class:`GainProblem` holds the checked data of one such problem and its solver and
  solves that P-step; :mod:`pwaqr_drake.synthesis.local` alternates it with a K-step
  (:func:`~pwaqr_drake.synthesis.local.synthesize_local`).
"""

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike
from pydrake.solvers import MathematicalProgram, MathematicalProgramResult

from ..analysis.certificate import Certificate, CertificateOptions
from ..errors import MethodError, ModelError, ShapeError
from ..model.cells import automatic_slabs, cone_rows, reachable_transitions, validate_slabs
from ..model.control import PiecewiseAffineControlLaw
from ..model.fingerprint import Fingerprint
from ..model.pwa import PiecewiseAffineSystem, as_system
from ..model.quadratic import PiecewiseQuadratic
from ..model.uncertainty import UncertainPWA
from ..sdp.lmi import AffineBlockMatrix, MatrixVariable
from ..sdp.solvers import SolveReport, make_options, make_solver, solver_status
from ..validation import with_overrides
from .options import CERTIFICATE_HINT, GainCertificateOptions
from .results import GainCertificateResult
from .cones import cone_pair_rows, cone_terms
from .robust import certify_law, robust_models


def _transitions(pwa, transitions):
    if isinstance(transitions, str):
        if transitions != "reachable":
            raise MethodError(f"transitions must be pairs or 'reachable'; got {transitions!r}")
        return reachable_transitions(pwa)
    return pwa.all_transitions() if transitions is None else pwa.check_transitions(transitions)


def _law(pwa, K, b):
    """The law ``u = K_i x + b_i``, validated (shapes by the law itself)."""
    law = PiecewiseAffineControlLaw(pwa, K, b)
    for i, (k, v) in enumerate(zip(law.K, law.b)):
        if not (np.all(np.isfinite(k)) and np.all(np.isfinite(v))):
            raise ModelError(f"mode {i}: the gain K or offset b has non-finite entries")
        if i in pwa.origin_modes and np.any(v):
            raise MethodError(f"mode {i}: b = {v} is nonzero but cell {i} contains the origin, "
                              "where V(0) = 0 and u(0) != 0 make the decrease condition (15) "
                              "fail; only I1 cells may carry an offset")
    return law


def _slab_modes(pwa, law, slabs):
    """The slabs of the modes certified with the S-procedure (module docstring)."""
    if slabs is not None:
        return validate_slabs(pwa, slabs)
    needed = [i for i in pwa.other_modes if np.any(pwa.c[i]) or np.any(law.b[i])]
    if not needed:
        return {}
    found = automatic_slabs(pwa)
    return {i: found[i] for i in needed}


def _check_x0(pwa, x0):
    if x0 is None:
        return None
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (pwa.num_states,):
        raise ShapeError(f"x0 must have shape ({pwa.num_states},); got {x0.shape}")
    pwa.mode_of(x0)
    return x0


def _lifted_maps(pwa, i, K_i, b_i):
    """``(step, lift, control)`` with ``x+ = step [x; 1]``, ``x = lift [x; 1]``,
    ``u = control [x; 1]``."""
    n = pwa.num_states
    step = np.hstack([pwa.A[i] + pwa.B[i] @ K_i, (pwa.B[i] @ b_i + pwa.c[i])[:, None]])
    lift = np.hstack([np.eye(n), np.zeros((n, 1))])
    return step, lift, np.hstack([K_i, b_i[:, None]])


class _LyapunovProgram:
    """The P-only SDP (G1)-(G3) of docs/math.md for fixed gains; ``discount < 1`` multiplies
    the next-step terms ``P_j`` by it (the annealing of
    :func:`~pwaqr_drake.synthesis.local.synthesize_local`)."""

    def __init__(self, pwa, Q, R, law, transitions, slabs, x0, discount=1.0, models=(),
                 cones=None, common=False, successor_products=True):
        # models: the vertex systems of a robust certificate (their decrease conditions
        # share P and each slab's multiplier, docs/math.md "Robust certificates").
        n = pwa.num_states
        prog = MathematicalProgram()
        self.prog = prog
        shared = MatrixVariable(prog, n, n, symmetric=True, name="P") if common else None
        self.P = [shared or MatrixVariable(prog, n, n, symmetric=True, name=f"P{i}")
                  for i in range(pwa.num_modes)]
        self.multipliers = {}
        for i, P_i in enumerate(self.P[:1] if common else self.P):
            positive = AffineBlockMatrix([n])
            positive.add(0, 0, P_i)
            positive.bind(prog)
        cones = cones or {}
        if common:
            # One V: pair (i, j)'s LMI is pair (i, i)'s (the cone of the successor aside).
            transitions = [(i, i) for i in range(pwa.num_modes)]
        for (i, j), model in ((pair, model) for pair in transitions
                              for model in (tuple(models) or (pwa,))):
            step, lift, control = _lifted_maps(model, i, law.K[i], law.b[i])
            stage = lift.T @ Q[i] @ lift + control.T @ R[i] @ control
            if i not in slabs:
                # (16): linear pair, so the row of the constant is zero; x block only.
                step, lift, stage = step[:, :n], lift[:, :n], stage[:n, :n]
            for p, slab in enumerate(slabs.get(i, (None,))):
                block = AffineBlockMatrix([len(stage)])
                block.add_constant(0, 0, -stage)
                block.add(0, 0, self.P[j], left=-discount * step.T, right=step)
                block.add(0, 0, self.P[i], left=lift.T, right=lift)
                if slab is not None:
                    multiplier = self.multipliers.get((i, j, p))
                    if multiplier is None:
                        multiplier = MatrixVariable(prog, 1, 1, name=f"lambda{i}_{j}_{p}")
                        prog.AddBoundingBoxConstraint(0.0, np.inf, multiplier.variables)
                        self.multipliers[(i, j, p)] = multiplier
                    block.add_scaled(0, 0, multiplier, slab.matrix())
                elif i in cones:
                    rows = cone_pair_rows(cones, i, j, step[:, :n], successor=not common)
                    multiplier = MatrixVariable(prog, len(rows), len(rows), symmetric=True,
                                                name=f"cone{i}_{j}")
                    prog.AddBoundingBoxConstraint(0.0, np.inf, multiplier.variables)
                    own = len(cones[i])
                    if not successor_products and len(rows) > own:
                        products = [k for k, entry in enumerate(multiplier.basis)
                                    if not np.any(entry[:own])]
                        prog.AddBoundingBoxConstraint(0.0, 0.0, multiplier.variables[products])
                    block.add(0, 0, multiplier, left=-rows.T, right=rows)
                    self.multipliers[(i, j, "cone")] = multiplier
                block.bind(prog)
        if x0 is None:
            for P_i in self.P:
                prog.AddLinearCost(P_i.coefficients(np.eye(n)), 0.0, P_i.variables)
        else:
            P_0 = self.P[pwa.mode_of(x0)]
            prog.AddLinearCost(P_0.coefficients(np.outer(x0, x0)), 0.0, P_0.variables)

    def values(self, result):
        P = tuple(0.5 * (v + v.T) for v in (P_i.value(result) for P_i in self.P))
        multipliers = {key: (v.value(result) if key[2] == "cone" else float(v.value(result)[0, 0]))
                       for key, v in self.multipliers.items()}
        return P, multipliers


def _bound(pwa, P, x0):
    if x0 is None:
        return float(sum(np.trace(P_i) for P_i in P))
    return float(x0 @ P[pwa.mode_of(x0)] @ x0)


def _solve(prog, solver_name, solver, options, build_time):
    start = time.perf_counter()
    result = solver.Solve(prog, None, options)
    report = SolveReport(solver=solver_name, solution_result=result.get_solution_result().name,
                         status=solver_status(result), build_time=build_time,
                         solve_time=time.perf_counter() - start)
    return result, report


def unsolved_message(report: SolveReport) -> str:
    """Why a P-step that did not solve certifies nothing (for a result's ``message``).

    Parameters
    ----------
    report : SolveReport
    """
    return (f"solver {report.solver} found no PWQ certificate for these gains: "
            f"{report.solution_result} ({report.status}); infeasibility means no V = x'P_i x "
            "certifies them within S (the gains may not stabilize the switched closed loop)")


def certify_gains(pwa: PiecewiseAffineSystem, K: Sequence[ArrayLike],
                  Q: ArrayLike | Sequence[ArrayLike], R: ArrayLike | Sequence[ArrayLike],
                  b: Sequence[ArrayLike] | None = None, x0: ArrayLike | None = None,
                  transitions: Sequence | str | None = None, slabs: dict | None = None, *,
                  cones: bool = False, common: bool = False,
                  options: GainCertificateOptions | None = None,
                  **overrides) -> GainCertificateResult:
    """The tightest PWQ certificate ``V = x' P_i x`` of given gains, by an SDP in ``P`` alone.

    Solves (G1)-(G3) of docs/math.md: the decrease condition (16) for every pair of ``S``
    (for S-procedure modes the ``[x; 1]`` matrix of (15) minus ``lambda`` times each slab
    matrix of (9)), ``P_i >= 0``, minimizing ``sum_i trace(P_i)`` or, given ``x0``, the cost
    bound (14) ``x0' P_{i(x0)} x0``. Blocks are ``n x n`` (or ``(n + 1) x (n + 1)``). The
    result is checked by :func:`pwaqr_drake.analysis.certificate.certify`.

    Parameters
    ----------
    pwa : PiecewiseAffineSystem or UncertainPWA
        An :class:`~pwaqr_drake.model.uncertainty.UncertainPWA` asks for a certificate of
        every model of the set: the conditions at every vertex model, sharing ``P`` and the
        multipliers, checked at the vertices and at sampled models
        (:func:`~pwaqr_drake.analysis.robust.robust_certify`); ``transitions`` pairs or None.
    K : sequence of (m, n) arrays
        One gain per mode, ``u = K_i x + b_i`` (the paper's sign).
    Q, R : array_like or sequence of array_like
        Cost matrices of (12), shared or one per mode.
    b : sequence of (m,) arrays, optional
        Offsets of a PWA law (26); zero when omitted; must be zero on ``I0`` cells.
    x0 : array_like, optional
        Minimize the bound from ``x0`` instead of ``sum_i trace(P_i)``.
    transitions : sequence of (int, int) or "reachable", optional
        The transition set ``S`` (all pairs when omitted).
    slabs : dict, optional
        ``{mode: [(F, f), ...]}`` for every ``I1`` mode (as
        :func:`pwaqr_drake.model.cells.validate_slabs`), applied to every ``I1`` mode. When
        omitted, the S-procedure is used only where (16) cannot hold, on the ``I1`` modes
        with an affine term ``c_i`` or offset ``b_i``, with
        :func:`pwaqr_drake.model.cells.automatic_slabs`.
    cones : bool, optional
        Give every linear mode whose cell has facets through the origin (an ``I0`` cone, e.g.
        the modes of a complementarity system with ``c = 0``) the cone S-procedure of
        docs/lcs.md: pair ``(i, j)`` need hold only for ``x`` in cone ``i`` whose successor is
        in cone ``j``. Without it such a pair must hold on all of ``R^n``. Not with an
        uncertainty set (the successor's cone depends on the model).
    common : bool, optional
        One ``P`` for every mode (a common quadratic V): pair ``(i, j)``'s LMI is then pair
        ``(i, i)``'s, so the SDP has one block per mode however many pairs ``S`` has (the
        successor's cone is not used); the certificate still checks every pair of ``S``.
    options : GainCertificateOptions, optional
        The settings (solver, its options, the certificate); the defaults when omitted.
    **overrides
        Fields of :class:`~pwaqr_drake.synthesis.options.GainCertificateOptions` by keyword
        (``solver=``, ``solver_options=``, ``certificate=CertificateOptions(...)``). The
        certificate's own settings (``tolerance``, ``samples_per_cell``, ``seed``) go in
        ``certificate=``: a flat ``tolerance=`` is an unknown option.

    Returns
    -------
    GainCertificateResult
        ``success=False`` with the solver status when no certificate exists or the solve
        failed, or with the certificate's failures when it does not pass.

    Raises
    ------
    ShapeError
        A gain, offset, cost or ``x0`` has the wrong shape (naming the mode and matrix).
    ModelError
        Non-finite gains; no slab bounds an ``I1`` cell that needs one.
    MethodError
        An offset on an ``I0`` cell; an unknown solver or transition keyword.
    OptionError
        ``options`` is not a :class:`~pwaqr_drake.synthesis.options.GainCertificateOptions`,
        an override names none of its fields (a flat ``tolerance=``, ``samples_per_cell=`` or
        ``seed=`` included: the message says where they go), a value is invalid, or a bad
        solver option.
    """
    uncertain = pwa if isinstance(pwa, UncertainPWA) else None
    pwa = as_system(pwa if uncertain is None else uncertain.nominal)
    # The settings, the certificate's included, are checked before any solve.
    settings = with_overrides(GainCertificateOptions, options, overrides, hint=CERTIFICATE_HINT)
    context = GainProblem.prepare(pwa, Q, R, K, b, transitions, slabs, x0, settings.solver,
                                  settings.solver_options, uncertain, cones=cones,
                                  common=common)
    fingerprint = Fingerprint.of(uncertain or pwa, context.Q, context.R)
    law, x0, transitions, slabs = context.law, context.x0, context.transitions, context.slabs
    P, multipliers, report = context.lyapunov_step(law)
    objective = "trace" if x0 is None else "x0"
    if P is None:
        return GainCertificateResult(
            K=law.K, b=law.b, V=PiecewiseQuadratic.lyapunov(()), objective=objective,
            bound=None, transitions=transitions,
            slabs=slabs, multipliers={}, report=report, certificate=None, success=False,
            message=unsolved_message(report), law=None, fingerprint=fingerprint)
    certificate, success, message = context.judge(law, P, multipliers, report,
                                                  settings.certificate)
    return GainCertificateResult(
        K=law.K, b=law.b, V=PiecewiseQuadratic.lyapunov(P), objective=objective,
        bound=_bound(pwa, P, x0),
        transitions=transitions, slabs=slabs, multipliers=multipliers, report=report,
        certificate=certificate, success=success, message=message,
        law=law if success else None, fingerprint=fingerprint)


class GainProblem:
    """The checked data of one gain problem and its solver, and the P-step on them.

    Build with :meth:`prepare`. Every solve's report is kept in ``spent`` (the local
    alternation of :mod:`pwaqr_drake.synthesis.local` adds its K-steps there).

    Parameters
    ----------
    pwa : PiecewiseAffineSystem
    Q, R : tuple
    law : PiecewiseAffineControlLaw
    x0 : ndarray
    transitions : tuple
    slabs : dict
    solver : tuple
    uncertain : UncertainPWA, optional
    cones : dict, optional
        ``{i: G_i}`` of :func:`~pwaqr_drake.model.cells.cone_rows`.
    common : bool, default False
    """

    #: Whether a cone multiplier may pair successor rows with successor rows
    #: (:func:`cone_pair_rows`); the cone alternation of :mod:`~pwaqr_drake.synthesis.local`
    #: leaves those products out, whose K-step terms would be quadratic in ``K``.
    successor_products = True

    def __init__(self, pwa: PiecewiseAffineSystem, Q: tuple, R: tuple,
                 law: PiecewiseAffineControlLaw, x0: np.ndarray | None, transitions: tuple,
                 slabs: dict, solver: tuple, uncertain: UncertainPWA | None = None,
                 cones: dict | None = None, common: bool = False):
        self.pwa, self.Q, self.R, self.law, self.x0 = pwa, Q, R, law, x0
        self.transitions, self.slabs = transitions, slabs
        self.uncertain = uncertain
        self.models = () if uncertain is None else robust_models(uncertain, None, [])[0]
        self.cones, self.common = cones or {}, common
        self.solver_name, self.solver, self.options = solver
        self.spent = []

    @classmethod
    def prepare(cls, pwa: PiecewiseAffineSystem, Q: ArrayLike | Sequence[ArrayLike],
                R: ArrayLike | Sequence[ArrayLike], K: Sequence[ArrayLike],
                b: Sequence[ArrayLike] | None, transitions: Sequence | str | None,
                slabs: dict | None, x0: ArrayLike | None, solver: str | None,
                solver_options: dict | None, uncertain: UncertainPWA | None = None, *,
                cones: bool = False, common: bool = False) -> "GainProblem":
        """The problem of :func:`certify_gains` with its arguments checked (the errors it
        documents), the solver made and its options checked; robust on ``uncertain``.

        Parameters
        ----------
        pwa : PiecewiseAffineSystem
        Q, R : array_like or Sequence[array_like]
        K, b : Sequence[array_like]
        transitions : Sequence or str
        slabs : dict
        x0 : array_like
        solver : str
        solver_options : dict
        uncertain : UncertainPWA, optional
            The set whose every model the certificate must cover.
        cones, common : bool
            As for :func:`certify_gains`.
        """
        if uncertain is not None:
            robust_models(uncertain, transitions, [])          # refuses "reachable"
            if cones:
                raise MethodError("cones=True takes no uncertainty set: the successor's cone "
                                  "of the S-procedure depends on the model")
        Q, R = pwa.per_mode_costs(Q, R)
        law = _law(pwa, K, b)
        x0 = _check_x0(pwa, x0)
        transitions = _transitions(pwa, transitions)
        slabs = _slab_modes(pwa, law, slabs)
        solver_name, solver_instance = make_solver(solver)
        options = make_options(solver_name, solver_instance, solver_options)
        linear = [i for i in pwa.origin_modes
                  if i not in slabs and not np.any(pwa.c[i]) and not np.any(law.b[i])]
        found = cone_rows(pwa, linear) if cones else {}
        return cls(pwa, Q, R, law, x0, transitions, slabs, (solver_name, solver_instance, options),
                   uncertain, found, bool(common))

    def solve(self, prog: MathematicalProgram,
              start: float) -> tuple[MathematicalProgramResult, SolveReport]:
        """Solve ``prog`` (built since ``start``, a ``perf_counter`` time): ``(result,
        report)``; the report is kept in ``spent``.

        Parameters
        ----------
        prog : MathematicalProgram
        start : float
        """
        result, report = _solve(prog, self.solver_name, self.solver, self.options,
                                time.perf_counter() - start)
        self.spent.append(report)
        return result, report

    def lyapunov_step(self, law: PiecewiseAffineControlLaw, discount: float = 1.0) -> tuple:
        """The P-only SDP: ``(P, multipliers, report)``, ``P`` None when unsolved.

        Parameters
        ----------
        law : PiecewiseAffineControlLaw
        discount : float, default 1.0
        """
        start = time.perf_counter()
        program = _LyapunovProgram(self.pwa, self.Q, self.R, law, self.transitions, self.slabs,
                                   self.x0, discount, self.models, self.cones, self.common,
                                   self.successor_products)
        result, report = self.solve(program.prog, start)
        if not report.solved:
            return None, {}, report
        return (*program.values(result), report)

    def bound(self, P: Sequence[np.ndarray]) -> float:
        """The objective of the P-step at ``P``: ``x0' P_i x0``, or ``sum_i trace(P_i)``.

        Parameters
        ----------
        P : Sequence[ndarray]
        """
        return _bound(self.pwa, P, self.x0)

    def judge(self, law: PiecewiseAffineControlLaw, P: Sequence[np.ndarray], multipliers: dict,
              report: SolveReport,
              checks: CertificateOptions) -> tuple[Certificate, bool, str]:
        """Certificate, success and message of a solved P-step (always checked).

        Parameters
        ----------
        law : PiecewiseAffineControlLaw
        P : Sequence[ndarray]
        multipliers : dict
        report : SolveReport
        checks : CertificateOptions
        """
        said = f"solver {report.solver} reported {report.solution_result} ({report.status})"
        sprocedure = cone_terms(self.pwa, law, multipliers, self.cones, self.transitions,
                                self.common)
        for (i, j, p), value in multipliers.items():
            if p != "cone":
                for pair in ([(i, j)] if not self.common else
                             [pair for pair in self.transitions if pair[0] == i]):
                    sprocedure.setdefault(pair, []).append(value * self.slabs[i][p].matrix())
        certificate = certify_law(self.uncertain or self.pwa, self.Q, self.R, law, P,
                                  self.transitions, sprocedure, checks, strict=checks.strict)
        success = certificate.passed
        message = certificate.summary() if success else f"{said} but the {certificate.summary()}"
        return certificate, success, message
