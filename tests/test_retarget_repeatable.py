"""Bitwise repeatability: the ProxSuite build the QP loads, the same QP from fresh solver objects, and
one command run in two processes (umr_pin/retarget/proxsuite_build.py says why)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from umr_pin.retarget import proxsuite_build
from umr_pin.retarget.qp import QPSettings, StepQP

PROXSUITE_DIR = Path(__import__("importlib").util.find_spec("proxsuite").submodule_search_locations[0])
HAS_PORTABLE = any(PROXSUITE_DIR.glob("proxsuite_pywrap.*"))


def _python(code: str, clean: bool = False, **env: str) -> subprocess.CompletedProcess:
    """Run ``code`` in a new interpreter with this environment (``clean``: without UMR_PIN_PROXSUITE)."""
    full = {k: v for k, v in os.environ.items() if not (clean and k == proxsuite_build.ENV_VAR)}
    full.update(env)
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=full, timeout=300)


@pytest.mark.skipif(not HAS_PORTABLE, reason="this ProxSuite install has no portable build")
def test_the_portable_build_is_loaded_and_the_cpu_probe_restored():
    out = _python("import umr_pin.retarget.qp\n"
                  "from umr_pin.retarget.proxsuite_build import loaded_build\n"
                  "import proxsuite, proxsuite.instructionset as i\n"
                  "print(loaded_build(), type(i.has_AVX2).__name__, proxsuite.proxqp.dense.QP.__module__)", clean=True)
    assert out.returncode == 0, out.stderr
    build, probe_type, qp_module = out.stdout.split()
    assert build == "proxsuite_pywrap" and qp_module.startswith("proxsuite.proxsuite_pywrap.")
    assert probe_type != "function"  # the real extension's function, not the stand-in lambda
    # in this process too (no test module imports ProxSuite before umr-pin)
    if os.environ.get(proxsuite_build.ENV_VAR, "portable") == "portable":
        assert proxsuite_build.loaded_build() == "proxsuite_pywrap"


def test_native_keeps_proxsuites_choice_and_a_bad_value_is_an_error():
    own = _python("import proxsuite\nfrom umr_pin.retarget.proxsuite_build import loaded_build\nprint(loaded_build())",
                  clean=True)
    native = _python("import umr_pin.retarget.qp\nfrom umr_pin.retarget.proxsuite_build import loaded_build\n"
                     "print(loaded_build())", UMR_PIN_PROXSUITE="native")
    assert own.returncode == 0 and native.returncode == 0, own.stderr + native.stderr
    assert native.stdout.split() == own.stdout.split()
    bad = _python("import umr_pin.retarget.qp", UMR_PIN_PROXSUITE="fast")
    assert bad.returncode != 0 and "UMR_PIN_PROXSUITE='fast'" in bad.stderr and "portable" in bad.stderr


def test_the_same_qp_gives_the_same_bits_from_fresh_solvers(rng):
    """35 variables, badly scaled columns, with and without the trust region: 40 new StepQP objects,
    each created after a malloc 16 bytes longer than the last (which moves ProxSuite's work buffers
    to another alignment).  With the AVX-512 build (UMR_PIN_PROXSUITE=native on this machine) each
    of 8 such problems gave 2 distinct answers."""
    nv = 35
    J = rng.normal(size=(120, nv)) * np.exp(rng.normal(size=nv))
    r = rng.normal(size=120)
    for settings in (QPSettings(trust_radius=np.inf), QPSettings()):
        answers, keep = set(), []
        for k in range(40):
            keep.append(bytearray(2000 + 16 * k))  # moves the next malloc by 16 bytes: another alignment
            step = StepQP(nv, settings=settings).solve(r, J)
            assert step.status.startswith("PROXQP_SOLVED")
            answers.add(step.dq.tobytes())
        assert len(answers) == 1, (settings.trust_radius, len(answers))


def test_one_command_in_two_processes_gives_the_same_bits(small_g1_correspondence, tmp_path):
    """PYTHONHASHSEED moves every allocation; with ProxSuite's AVX-512 build two such runs of the G1
    demo differed by up to 5e-3 rad."""
    _, corr = small_g1_correspondence
    outs = []
    for seed in ("1", "2"):
        out = tmp_path / f"r{seed}.npz"
        code = ("import sys\nfrom umr_pin.cli import main\n"
                f"sys.exit(main(['retarget', 'demo', '--robot', 'g1', '--correspondence', {str(corr)!r}, "
                f"'--end', '120', '--quiet', '--out', {str(out)!r}]))")
        run = _python(code, PYTHONHASHSEED=seed)
        assert run.returncode == 0, run.stderr
        outs.append(np.load(out)["qpos"])
    assert np.array_equal(outs[0], outs[1])
