"""Which of ProxSuite's builds the step QP uses: the portable one, so that a solve repeats bit for bit.

ProxSuite's wheel carries three builds of one extension (``proxsuite_pywrap``: SSE2 only,
``proxsuite_pywrap_avx2``, ``proxsuite_pywrap_avx512``), and the package's ``__init__`` loads the
widest one the CPU runs.  The vectorised builds sum in an order that depends on where their work
buffers lie in memory: the same QP solved by a new object can differ in the last bits (38 of 587
recorded G1 demo problems, by up to 5e-14); warm starts carry that on (2e-12 in x and 4e-6 in the
multipliers 85 solves later), until a multiplier-sign test or a working-set choice goes the other
way.  Two runs of one command then ended the G1 demo up to 2.5e-4 rad apart (5e-3 rad with another
PYTHONHASHSEED, which only moves allocations), and two Retargeters in one process differed too.  The
portable build gives the same bits whatever the memory layout (the G1 demo under four hash seeds:
one result) and costs 2-3 % of Stage II's speed (G1 demo 105-106 against 108-109 frames/s).

The package has no switch for it, so :func:`load` imports it while its CPU probe (the submodule
``proxsuite.instructionset``, which the package's own import finds in ``sys.modules``) answers "no
AVX", then removes that stand-in so that a later import of the probe gets the real one.  Set
``UMR_PIN_PROXSUITE=native`` to keep ProxSuite's own choice (faster, not repeatable).  A process
that imported ProxSuite before umr-pin keeps the build it loaded (loading a second build of the
same nanobind extension aborts the process).
"""

from __future__ import annotations

import importlib
import logging
import os
import sys
import types

log = logging.getLogger(__name__)

#: Environment variable: ``portable`` (default) or ``native``.
ENV_VAR = "UMR_PIN_PROXSUITE"

_PROBE = "proxsuite.instructionset"
_BUILDS = ("proxsuite_pywrap_avx512", "proxsuite_pywrap_avx2", "proxsuite_pywrap")


def loaded_build() -> str | None:
    """The name of the ProxSuite extension loaded in this process (None: not imported yet)."""
    for name in _BUILDS:
        if f"proxsuite.{name}" in sys.modules:
            return name
    return None


def load() -> types.ModuleType:
    """ProxSuite's ``proxqp`` module, from its portable build unless :data:`ENV_VAR` says ``native``
    or ProxSuite is already imported."""
    choice = os.environ.get(ENV_VAR, "portable").strip().lower()
    if choice not in ("portable", "native"):
        from umr_pin.errors import ConfigError

        raise ConfigError(f"{ENV_VAR}={choice!r}; expected 'portable' or 'native'")
    if choice == "native" or "proxsuite" in sys.modules:
        import proxsuite

        if choice == "portable" and loaded_build() != "proxsuite_pywrap":
            log.info("ProxSuite was imported before umr-pin (build %s): QP solutions may differ in the "
                     "last bits from run to run", loaded_build())
        return proxsuite.proxqp
    probe = types.ModuleType(_PROBE)
    probe.has_AVX512F = probe.has_AVX2 = lambda: False
    sys.modules[_PROBE] = probe
    try:
        importlib.import_module("proxsuite")
    finally:
        if sys.modules.get(_PROBE) is probe:
            del sys.modules[_PROBE]
        pkg = sys.modules.get("proxsuite")
        if pkg is not None and pkg.__dict__.get("instructionset") is probe:
            del pkg.instructionset
    pkg = sys.modules["proxsuite"]
    if loaded_build() is None:  # a layout without the portable extension: let ProxSuite choose
        log.info("ProxSuite has no portable build here; using its own choice")
        for name in [m for m in sys.modules if m == "proxsuite" or m.startswith("proxsuite.")]:
            del sys.modules[name]
        pkg = importlib.import_module("proxsuite")
    return pkg.proxqp
