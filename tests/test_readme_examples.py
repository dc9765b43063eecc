"""The README's "your own robot" examples run, print what the README says, and agree with
references computed here without the package: the exact zero-order hold of the contact mode
(a matrix exponential), the nonlinear robot integrated by SciPy, and the PWA loop stepped in
NumPy from the YAML file read as plain YAML. The README's layout table matches the package."""

import re
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg
import yaml

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def block(language, marker):
    """The README's one ``language`` code block that contains ``marker``."""
    blocks = [b for b in re.findall(rf"```{language}\n(.*?)```", README, re.S) if marker in b]
    assert len(blocks) == 1, (marker, len(blocks))
    return blocks[0]


def run_block(marker, capsys, monkeypatch):
    """Execute the README's Python block containing ``marker`` from the repository's root (as
    the README says) and return its namespace and printed lines."""
    monkeypatch.chdir(ROOT)
    namespace = {}
    exec(compile(block("python", marker), "README.md", "exec"), namespace)
    return namespace, capsys.readouterr().out.strip().splitlines()


def numbers(line):
    return [float(token) for token in re.findall(r"-?\d+\.\d*(?:e-?\d+)?", line)]


def test_taylor_example_matches_the_exact_hold_and_the_integrated_robot(capsys, monkeypatch):
    ns, printed = run_block("taylor_pwa(", capsys, monkeypatch)
    # The contact mode, expanded at p = 2: xdot = J x + g with J = [[0, 1], [-10, 0]] and
    # g = f(2, 0) - J [2, 0] = [0, 10]; its hold over 0.1 s is the exponential of [[J, g], [0, 0]].
    J, g = np.array([[0.0, 1.0], [-10.0, 0.0]]), np.array([0.0, 10.0])
    augmented = np.zeros((3, 3))
    augmented[:2, :2], augmented[:2, 2] = J, g
    exact_c = (scipy.linalg.expm(0.1 * augmented))[:2, 2]
    assert numbers(printed[0]) == pytest.approx(exact_c, abs=1e-8)
    assert exact_c == pytest.approx([0.04958472, 0.98341647], abs=1e-8)   # the README's comment

    # The robot integrated by SciPy under the law, held over each step (the lowest cell wins
    # on the wall, as in the package).
    K = ns["result"].K
    x, states = np.array([2.5, 0.0]), [np.array([2.5, 0.0])]
    for _ in range(100):
        u = ((K[0] if x[0] <= 1.0 else K[1]) @ x).item()
        flow = scipy.integrate.solve_ivp(
            lambda t, y: [y[1], u - 10.0 * max(0.0, y[0] - 1.0)], (0.0, 0.1), x,
            rtol=1e-11, atol=1e-12, max_step=0.005)
        x = flow.y[:, -1]
        states.append(x)
    states = np.array(states)
    assert np.abs(ns["on_robot"].states - states).max() < 1e-4        # Drake's integrator
    gap = np.abs(states - ns["on_model"].states).max()
    assert numbers(printed[1])[0] == pytest.approx(gap, abs=1e-4)
    assert numbers(printed[1])[0] == pytest.approx(0.000457, abs=2e-6)   # the README's comment
    assert np.linalg.norm(states[-1]) < 1e-4                           # it settles on the robot


def numpy_run(spec, gains, offsets, x0, steps):
    """The closed loop of the YAML file's system stepped in NumPy: cost and final state."""
    modes = spec["modes"]
    A = [np.array(m["A"], float) for m in modes]
    B = [np.array(m["B"], float) for m in modes]
    c = [np.array(m.get("c", [0.0, 0.0]), float) for m in modes]
    Q, R = np.array(spec["costs"]["Q"], float), np.array(spec["costs"]["R"], float)
    x, cost = np.array(x0, float), 0.0
    for _ in range(steps):
        i = 0 if x[0] <= modes[0]["cell"]["upper"][0] else 1
        u = gains[i] @ x + offsets[i]
        cost += x @ Q @ x + u @ R @ u
        x = A[i] @ x + B[i] @ u + c[i]
    return cost, x


def test_yaml_example_prints_a_cost_below_its_bound_as_a_numpy_loop_finds(capsys, monkeypatch):
    spec = yaml.safe_load((ROOT / "examples" / "wall_contact.yaml").read_text())
    assert yaml.safe_load(block("yaml", "wall_contact")) == spec       # README shows the file
    assert spec["modes"][1]["c"] == [0, 1]                             # an affine contact mode
    ns, printed = run_block("load_system(", capsys, monkeypatch)
    x0 = np.array([2.5, 0.0])

    result = ns["result"]
    cost, final = numpy_run(spec, result.K, [np.zeros(1)] * 2, x0, 200)
    printed_cost, printed_bound = numbers(printed[0])
    assert printed_cost == pytest.approx(cost, rel=1e-9) and np.linalg.norm(final) < 1e-8
    assert printed_bound == pytest.approx(x0 @ result.P[1] @ x0, rel=1e-12)   # V(x0), cell 1
    assert (printed_cost, printed_bound) == pytest.approx((645.6332, 1804.0433), rel=1e-5)
    assert printed_cost <= printed_bound

    tighter = ns["tighter"]
    cost, _ = numpy_run(spec, tighter.K, tighter.b, x0, 200)
    printed_cost, printed_bound = numbers(printed[1])
    value = x0 @ tighter.P[1] @ x0 + 2 * tighter.q[1] @ x0 + tighter.r[1]
    assert printed_cost == pytest.approx(cost, rel=1e-9)
    assert printed_bound == pytest.approx(value, rel=1e-9)
    assert (printed_cost, printed_bound) == pytest.approx((519.8976, 1061.9348), rel=1e-5)
    assert printed_cost <= printed_bound < numbers(printed[0])[1]

    assert numbers(printed[2]) == [0.0]           # the Diagram steps the same loop exactly

    # The bound holds from every state whose run stays in the domain: from a grid of the
    # certified region (where the region guarantees it), each NumPy run costs at most V.
    from pwaqr_drake import certified_region
    region = certified_region(result, ns["pwa"])
    checked = 0
    for p in np.linspace(-3, 3, 13):
        for v in np.linspace(-6, 6, 13):
            x = np.array([p, v])
            if region.contains(x):
                cost, final = numpy_run(spec, result.K, [np.zeros(1)] * 2, x, 300)
                assert cost <= result.cost_bound(x) * (1 + 1e-9) and np.linalg.norm(final) < 1e-6
                checked += 1
    assert checked > 50


def subpackages():
    package = ROOT / "pwaqr_drake"
    return {p.name: sorted(m.stem for m in p.glob("*.py") if m.stem != "__init__")
            for p in sorted(package.iterdir())
            if (p / "__init__.py").exists() and not p.is_symlink()}


def test_readme_layout_names_each_subpackage_once_and_only_modules_that_exist():
    rows = re.findall(r"^\| `pwaqr_drake/(\w+)/` \| (.*) \|$", README, re.M)
    assert sorted(name for name, _ in rows) == sorted(subpackages())
    for name, text in rows:
        listed = re.findall(r"`(\w+)\.py`", text)
        assert len(listed) == len(set(listed)), (name, listed)     # none named twice
        assert set(listed) <= set(subpackages()[name]), (name, listed)


def test_architecture_lists_every_module_of_every_subpackage_once():
    text = (ROOT / "docs" / "architecture.md").read_text()
    for name, modules in subpackages().items():
        section = re.search(rf"^\*\*{name}/\*\*.*?\n\n(.*?)(?:\n\n|\Z)", text, re.M | re.S)
        assert section, f"docs/architecture.md has no table for {name}/"
        listed = re.findall(r"^\| ((?:`\w+\.py`(?:, )?)+) \|", section.group(1), re.M)
        listed = [m for cell in listed for m in re.findall(r"`(\w+)\.py`", cell)]
        assert len(listed) == len(set(listed)), (name, listed)
        missing, stale = set(modules) - set(listed), set(listed) - set(modules)
        assert not missing and not stale, (
            f"docs/architecture.md, {name}/: add {sorted(missing)}, remove {sorted(stale)}")


def test_readme_command_lines_run_and_agree_with_the_python_example(tmp_path, monkeypatch, capsys):
    import shlex
    import shutil

    from pwaqr_drake.cli import main

    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    commands = [line for line in block("text", "pwaqr-drake synthesize").splitlines() if line]
    assert len(commands) == 4
    outputs = []
    for command in commands:
        words = shlex.split(command)
        assert words[0] == "pwaqr-drake"
        assert main(words[1:]) == 0, command
        outputs.append(capsys.readouterr().out)
    # The wall system's run: the cost of the NumPy loop and the bound of the Python example.
    from pwaqr_drake import load_system, synthesize_pl
    system = load_system(ROOT / "examples" / "wall_contact.yaml")
    result = synthesize_pl(system.pwa, system.Q, system.R, method="SDP2*")
    spec = yaml.safe_load((ROOT / "examples" / "wall_contact.yaml").read_text())
    cost, _ = numpy_run(spec, result.K, [np.zeros(1)] * 2, [2.5, 0.0], 200)
    assert float(re.search(r"cost over 200 steps: ([\d.]+)", outputs[1]).group(1)) == \
        pytest.approx(cost, abs=1e-3)
    assert float(re.search(r"certified bound x0' P x0: ([\d.]+)", outputs[1]).group(1)) == \
        pytest.approx(result.cost_bound([2.5, 0.0]), abs=0.01)
    # The 4-cell system's SDP1 bound from [-4, -5], as the paper's table (151.7 there).
    assert float(re.search(r"certified bound x0' P x0: ([\d.]+)", outputs[3]).group(1)) == \
        pytest.approx(151.715, abs=1e-3)
    assert (tmp_path / "wall.png").stat().st_size > 10_000 and (tmp_path / "run.png").exists()
