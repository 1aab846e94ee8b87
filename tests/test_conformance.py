"""check_model (orchestrator/studies/conformance.py): every shipped model and the Kuramoto example pass it, and
a model that breaks a rule is named with the check it failed."""
from __future__ import annotations

from pathlib import Path

import pytest
from etswarm.orchestrator.cli import main
from etswarm.orchestrator.studies.conformance import ModelCheckFailed, check_model

from tests.helpers import ROOT, SCENARIOS


@pytest.mark.parametrize("path", [SCENARIOS / "consensus_switching.toml", ROOT / "examples" / "dfj" / "dfj_4agents.toml",
                                  SCENARIOS / "formation_stopgo.toml", SCENARIOS / "arm_switch_1s.toml",
                                  ROOT / "examples" / "li2021" / "example51.toml", ROOT / "examples" / "hu2020" / "example.toml",
                                  ROOT / "examples" / "kuramoto" / "kuramoto.toml"], ids=lambda p: p.stem)
def test_every_shipped_model_and_the_kuramoto_example_pass_check_model(path: Path) -> None:
    passed = check_model(path, duration=0.1 if path.stem == "formation_stopgo" else 0.3)  # (the formation's dt is 0.4 ms: 250 samples)
    assert {"one seed, one result", "the distributed engine is the in-process engine", "a host of one agent is a host of all"} <= set(passed)
    if path.stem in ("consensus_switching", "example51"):  # run on the event clock (dfj_4agents' rule "dfj" exchanges state samples: refused)
        assert "the event clock is the lock-step clock" in passed


BROKEN = '''
import numpy as np
from kuramoto import Kuramoto, Oscillator

class Drifting(Oscillator):
    def control(self):  # a hidden clock: what a host computes depends on how many agents it holds
        Drifting.calls = getattr(Drifting, "calls", 0) + 1
        return super().control() + 1e-9 * Drifting.calls

class Model(Kuramoto):
    def agents(self, s, configs):
        return {c["id"]: Drifting(c["id"], *s.params, s.dt) for c in configs}

class Shapes(Kuramoto):
    def plant(self, s):
        plant = super().plant(s)
        plant.states = lambda: {i: np.zeros(2) for i in plant.theta}
        return plant
'''


@pytest.mark.parametrize("attribute, check", [("Model", "one seed, one result"), ("Shapes", "the plant holds every agent")])
def test_a_model_that_breaks_a_rule_is_named_with_the_check(tmp_path: Path, capsys: pytest.CaptureFixture[str], attribute: str,
                                                            check: str) -> None:
    (tmp_path / "kuramoto.py").write_text((ROOT / "examples" / "kuramoto" / "kuramoto.py").read_text())
    (tmp_path / "broken.py").write_text(BROKEN)
    text = (ROOT / "examples" / "kuramoto" / "kuramoto.toml").read_text().replace('model = "kuramoto:Kuramoto"', f'model = "broken:{attribute}"')
    assert f"broken:{attribute}" in text
    (tmp_path / "s.toml").write_text(text)
    with pytest.raises(ModelCheckFailed, match=check):
        check_model(tmp_path / "s.toml", duration=0.2, distributed=False)
    assert main(["check-model", str(tmp_path / "s.toml"), "--duration", "0.2", "--inprocess-only"]) == 1
    assert f"check '{check}'" in capsys.readouterr().err
