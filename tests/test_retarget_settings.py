"""RetargetSettings: TOML in, JSON out, unknown keys and bad values refused."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest

from umr_pin.errors import ConfigError
from umr_pin.retarget.settings import ContactSettings, RetargetSettings


def test_toml_round_trip(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('mode = "bidirectional"\n[contacts]\ntau = 0.08\nanchors = false\n'
                 "[solver]\niters = 2\n[solver.qp]\ntrust_radius = 0.3\n[dp]\nswitch_cost = 0.02\n")
    s = RetargetSettings.from_toml(p)
    assert s.mode == "bidirectional" and s.contacts.tau == 0.08 and not s.contacts.anchors
    assert s.solver.iters == 2 and s.solver.qp.trust_radius == 0.3 and s.dp.switch_cost == 0.02
    assert s.solver.first_iters == RetargetSettings().solver.first_iters  # untouched keys keep defaults
    d = json.loads(s.to_json())
    assert d["contacts"]["tau"] == 0.08 and d["solver"]["qp"]["trust_radius"] == 0.3
    assert RetargetSettings.from_dict(d) == s


def test_a_partial_table_keeps_the_other_defaults_of_retarget_settings():
    # RetargetSettings().solver differs from the bare SolverSettings() (3 iterations, cost_tol 3e-2
    # vs 1 and 1e-6): setting one key of [solver.qp] must not reset [solver] to the bare defaults
    d = RetargetSettings()
    s = RetargetSettings.from_dict({"solver": {"qp": {"max_rows": 128}}})
    assert s.solver.qp.max_rows == 128
    assert s.solver == dataclasses.replace(d.solver, qp=dataclasses.replace(d.solver.qp, max_rows=128))
    assert s.solver.iters == 3 and s.solver.cost_tol == 3e-2
    assert RetargetSettings.from_dict({"solver": {"iters": 2}}).solver.step_tol == d.solver.step_tol
    assert RetargetSettings.from_dict({}) == d


@pytest.mark.parametrize("text, word", [
    ("[contacts]\ntaux = 1\n", "contacts.taux"),
    ("bogus = 1\n", "bogus"),
    ('mode = "both"\n', "mode"),
    ("[solver]\niters = 0\n", "iters"),
    ('[contacts]\ntau = "x"\n', "contacts.tau"),
    ("[targets]\nchunk_size = 1.5\n", "targets.chunk_size"),
    ("[selection]\nleg_normal_scale = -1.0\n", "selection.leg_normal_scale"),
    ('[solver.qp]\nbackend = "osqp"\n', "[solver.qp] QPSettings.backend must be one of proxsuite, daqp"),
    ("[solver.qp]\ndamping = -1.0\n", "[solver.qp] QPSettings.damping"),
    ("[contacts]\nslip_margin = -0.1\n", "contacts.slip_margin must be >= 0"),
])
def test_bad_settings_are_config_errors(tmp_path, text, word):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=re.escape(word)) as err:
        RetargetSettings.from_toml(p)
    assert str(p) in str(err.value)  # the message names the file


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        RetargetSettings.from_toml(tmp_path / "none.toml")


def test_to_toml_round_trips_and_docs_settings_lists_the_defaults(tmp_path):
    from pathlib import Path

    st = RetargetSettings(mode="bidirectional", contacts=ContactSettings(anchor_speed=float("inf"), anchor_cost=7.0))
    p = tmp_path / "s.toml"
    p.write_text(st.to_toml())
    assert RetargetSettings.from_toml(p) == st
    doc = Path(__file__).resolve().parents[1] / "docs" / "settings.toml"
    body = "\n".join(line for line in doc.read_text().splitlines() if not line.startswith("# ") or " = " in line)
    assert body.strip() == RetargetSettings().to_toml().strip(), "regenerate docs/settings.toml (see its header)"
    assert RetargetSettings.from_toml(doc) == RetargetSettings()
