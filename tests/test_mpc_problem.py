"""The MPC floor's one problem value: MPCProblem.rows (the one writer of a sequence's rows)
against the former condensed dictionary, the terminal kinds, the single SolveStatus (never a
string) and the receding-horizon protocol of both MPCs."""

import ast
import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from pydrake.geometry.optimization import HPolyhedron

from pwaqr_drake import ModelError, MPCController, OptionError, synthesize_pl
from pwaqr_drake.model.quadratic import PiecewiseQuadratic, least_value
from pwaqr_drake.mpc import push_limit
from pwaqr_drake.mpc.certified import CertifiedMPC
from pwaqr_drake.mpc.condense import condense
from pwaqr_drake.mpc.hybrid import HybridMPC
from pwaqr_drake.mpc.problem import TerminalKind, TerminalPiece
from pwaqr_drake.mpc.solution import RecedingHorizon
from pwaqr_drake.mpc.terminal import lqr_terminal
from pwaqr_drake.records import SolveStatus
from pwaqr_drake.systems import four_cell, pendulum_wall

PACKAGE = Path(__file__).resolve().parents[1] / "pwaqr_drake"
INPUTS = ([-30.0], [30.0])


def condensed_as_before(pwa, Q, R, sequence, stage_cells, piece, Fu, fu):
    """The condensed QP as mpc/condense.py wrote it before MPCProblem.rows (a 15-key dict,
    its own reading of the stage cells, inputs and terminal piece): the reference."""
    *modes, _ = sequence
    N = len(modes)
    n, m = pwa.num_states, pwa.num_inputs
    Phi, Gam, phi = np.eye(n), np.zeros((n, N * m)), np.zeros(n)
    H = np.zeros((N * m, N * m))
    F, f = np.zeros((N * m, n)), np.zeros(N * m)
    Y, y, w = np.zeros((n, n)), np.zeros(n), 0.0
    A_rows, b_rows, E_rows = [], [], []
    for k, i in enumerate(modes):
        H += Gam.T @ Q[i] @ Gam
        H[k * m:(k + 1) * m, k * m:(k + 1) * m] += R[i]
        F += Gam.T @ Q[i] @ Phi
        f += Gam.T @ Q[i] @ phi
        Y += Phi.T @ Q[i] @ Phi
        y += Phi.T @ Q[i] @ phi
        w += phi @ Q[i] @ phi
        if k > 0:
            Hc, hc = stage_cells[i]
            A_rows.append(Hc @ Gam), b_rows.append(hc - Hc @ phi), E_rows.append(-Hc @ Phi)
        select = np.zeros((m, N * m))
        select[:, k * m:(k + 1) * m] = np.eye(m)
        A_rows.append(Fu @ select), b_rows.append(fu), E_rows.append(np.zeros((len(fu), n)))
        Phi, Gam, phi = (pwa.A[i] @ Phi, pwa.A[i] @ Gam + pwa.B[i] @ select,
                         pwa.A[i] @ phi + pwa.c[i])
    P, q, r = piece.P, piece.q, piece.r
    A_rows.append(piece.H @ Gam), b_rows.append(piece.h - piece.H @ phi)
    E_rows.append(-piece.H @ Phi)
    H += Gam.T @ P @ Gam
    F += Gam.T @ P @ Phi
    f += Gam.T @ (P @ phi + q)
    Y += Phi.T @ P @ Phi
    y += Phi.T @ (P @ phi + q)
    w += phi @ P @ phi + 2.0 * q @ phi + r
    H = 0.5 * (H + H.T)
    Linv_T = scipy.linalg.solve_triangular(np.linalg.cholesky(H), np.eye(N * m), lower=True).T
    return {"H": H, "Hinv": Linv_T @ Linv_T.T, "F": F, "f": f, "Y": Y, "y": y,
            "w": np.array(w), "A": np.vstack(A_rows), "b": np.concatenate(b_rows),
            "E": np.vstack(E_rows), "Phi": Phi, "Gam": Gam, "phi": phi}


def random_piece(rng, n, m, mode):
    M = rng.normal(size=(n, n))
    H = np.vstack([np.eye(n), -np.eye(n)])
    return TerminalPiece(PiecewiseQuadratic.of(M @ M.T + np.eye(n), rng.normal(size=n),
                                               float(rng.uniform(1.0, 2.0))),
                         H, rng.uniform(0.5, 1.0, size=2 * n), float(rng.uniform(5.0, 9.0)),
                         rng.normal(size=(m, n)), rng.normal(size=m), mode, "random")


@pytest.fixture(scope="module")
def random_mpc():
    """The pendulum on its wall at N = 3 with two random pieces given by hand and a margin."""
    rng = np.random.default_rng(11)
    pwa = pendulum_wall.make_system()
    pieces = [random_piece(rng, 2, 1, mode) for mode in (0, 1)]
    return CertifiedMPC(pwa, pieces, 3, pendulum_wall.Q, pendulum_wall.R, input_bounds=INPUTS,
                        margin=1e-3)


def test_the_one_rows_writer_gives_the_former_condensed_data(random_mpc):
    mpc, problem = random_mpc, random_mpc.problem
    pwa, rng = mpc.pwa, np.random.default_rng(5)
    sequences = problem.sequences(0) + problem.sequences(1)
    Fu, fu = problem.inputs
    for index in rng.choice(len(sequences), size=6, replace=False):
        sequence = sequences[index]
        rows = problem.rows(sequence)
        assert rows.sequence == sequence and rows.piece is problem.pieces[sequence[-1]]
        assert len(rows.stages) == problem.horizon - 1
        new = condense(rows)
        old = condensed_as_before(pwa, problem.Q, problem.R, sequence, problem.stage_cells,
                                  problem.pieces[sequence[-1]], Fu, fu)
        for key, value in old.items():
            np.testing.assert_allclose(getattr(new, key), value, rtol=1e-13, atol=1e-13,
                                       err_msg=key)
        # The record's cost is the condensed quadratic's.
        U = rng.normal(size=new.H.shape[0])
        x0 = rng.normal(size=2)
        g = old["F"] @ x0 + old["f"]
        reference = (U @ old["H"] @ U + 2 * U @ g + x0 @ old["Y"] @ x0 + 2 * old["y"] @ x0
                     + float(old["w"]))
        assert new.cost(U, x0) == pytest.approx(reference, rel=1e-12)


def test_rows_and_sequences_check_their_arguments(random_mpc):
    problem = random_mpc.problem
    assert len(problem.sequences(1)) == 2 ** 2 * 2
    assert all(q[0] == 1 and len(q) == 4 for q in problem.sequences(1))
    for bad in ((0, 0, 0), (0, 0, 0, 2), (0, 2, 0, 0), ()):
        with pytest.raises(OptionError, match="sequence"):
            problem.rows(bad)
    with pytest.raises(OptionError, match="first"):
        problem.sequences(2)


def test_terminal_pieces_carry_their_kind():
    pwa = four_cell.make_system()
    sdp2 = synthesize_pl(pwa, four_cell.Q, four_cell.R)
    local = lqr_terminal(pwa, four_cell.Q, four_cell.R)
    mpc = CertifiedMPC(pwa, sdp2, 1, four_cell.Q, four_cell.R, local_terminal=local)
    kinds = [piece.kind for piece in mpc.problem.pieces]
    assert kinds == [TerminalKind.CELL] * pwa.num_modes + [TerminalKind.INVARIANT]
    # A piece given by hand must be INVARIANT: a CELL piece's shift is checked on the domain,
    # which holds only with every cell's piece of the same V.
    cell_piece = mpc.problem.pieces[0]
    with pytest.raises(OptionError, match="INVARIANT"):
        CertifiedMPC(pwa, [sdp2, cell_piece], 1, four_cell.Q, four_cell.R)
    given = replace(cell_piece, kind=TerminalKind.INVARIANT)
    both = CertifiedMPC(pwa, [sdp2, given], 1, four_cell.Q, four_cell.R)
    assert both.problem.pieces[-1].kind is TerminalKind.INVARIANT
    hybrid = HybridMPC(pwa, 2, four_cell.Q, four_cell.R, state_bounds=([-10.0] * 2, [10.0] * 2),
                       solver="bnb")
    (piece,) = hybrid.problem.pieces
    assert piece.kind is TerminalKind.COST and piece.K is None


def test_every_solve_reports_a_solve_status():
    pwa = four_cell.make_system()
    x0 = four_cell.PAPER_X0
    hybrid = HybridMPC(pwa, 2, four_cell.Q, four_cell.R, state_bounds=([-10.0] * 2, [10.0] * 2),
                       solver="bnb")
    sdp2 = synthesize_pl(pwa, four_cell.Q, four_cell.R)
    certified = CertifiedMPC(pwa, sdp2, 1, four_cell.Q, four_cell.R)
    for mpc in (hybrid, certified):
        assert isinstance(mpc, RecedingHorizon)
        solution = mpc.solve(x0)
        assert solution.status is SolveStatus.OPTIMAL and solution.success and solution.optimal
        # The receding step from x0 with nothing stored is the exact optimum's first input.
        mpc.reset()
        assert mpc.control(x0) == pytest.approx(solution.inputs[0], rel=1e-5, abs=1e-7)
        mpc.reset()
    minimum = least_value(np.eye(2), np.zeros(2), 0.0, np.eye(2), -np.ones(2))
    assert minimum.status is SolveStatus.OPTIMAL and minimum.value == pytest.approx(2.0)
    limit = push_limit.largest_push(pwa, [1.0, 0.0], (0, 0), at_rest=False)
    assert isinstance(limit.status, SolveStatus)
    assert str(SolveStatus.INFEASIBLE) == "infeasible"


def test_the_controller_takes_only_the_receding_horizon_protocol():
    with pytest.raises(ModelError, match="receding-horizon protocol"):
        MPCController(object())


STATUS_WORDS = {"optimal", "suboptimal", "infeasible", "unresolved", "unbounded", "failed",
                "solved", "primalinfeasible", "dualinfeasible", "almostsolved", "inaccurate"}


def _is_status(node):
    name = node.id if isinstance(node, ast.Name) else getattr(node, "attr", "")
    return "status" in name.lower()


def _strings(node):
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return [node.value]
    if isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return [s for e in node.elts for s in _strings(e)]
    return []


def test_no_status_is_compared_as_a_string():
    # A status is a SolveStatus (or a solver's own enum where it is read): comparing one with
    # text (``status == "optimal"``, ``"Infeasible" in name``) is what the enum replaced.
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if not isinstance(node, ast.Compare):
                continue
            sides = [node.left, *node.comparators]
            words = [s for side in sides for s in _strings(side)]
            status_side = any(_is_status(side) for side in sides)
            if (status_side and words) or any(w.lower() in STATUS_WORDS and any(
                    isinstance(side, ast.Name) and side.id == "name" for side in sides)
                    for w in words):
                found.append(f"{path.relative_to(PACKAGE)}:{node.lineno}")
    assert found == []
