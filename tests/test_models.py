"""Models and trigger rules as plug-ins: a user's model from a folder outside the repository runs in
both engines and under regress; bad plug-in code is a clear error naming the key and the import path."""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from etswarm.orchestrator.cli import main

from tests.helpers import ROOT, small, write

EXAMPLE = ROOT / "examples" / "kuramoto"
ETSWARM = str(Path(sys.executable).parent / "etswarm")


def user_folder(tmp_path: Path, duration: float = 2.0) -> Path:
    """The example model in a folder of its own, beside files named like etswarm's roles."""
    folder = tmp_path / "lab"
    folder.mkdir()
    shutil.copy(EXAMPLE / "kuramoto.py", folder / "kuramoto.py")
    text = (EXAMPLE / "kuramoto.toml").read_text().replace("duration = 10.0", f"duration = {duration}")
    (folder / "kuramoto.toml").write_text(text)
    for name in ("plant", "agent", "netem", "runtime", "contracts"):
        (folder / f"{name}.py").write_text(f"raise SystemExit('the user\\'s {name}.py was imported')\n")
    return folder


def etswarm(folder: Path, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([ETSWARM, *args], cwd=folder, capture_output=True, text=True, timeout=300)


def test_a_users_model_runs_distributed_and_in_process_alike_from_its_own_folder(tmp_path: Path) -> None:
    folder = user_folder(tmp_path)
    ref = etswarm(folder, "run", "kuramoto.toml", "--engine", "inprocess", "--out", "ref", "--quiet")
    assert ref.returncode == 0, ref.stderr
    dist = etswarm(folder, "run", "kuramoto.toml", "--agents-per-process", "2", "--out", "dist", "--quiet")
    assert dist.returncode == 0, dist.stderr
    a, b = (json.loads((folder / d / "results.json").read_text()) for d in ("ref", "dist"))
    assert b["complete"] and b["engine"] == "distributed" and len(b["processes"]) == 2 + 4
    assert a["broadcasts"] == b["broadcasts"] and a["final_error"] == b["final_error"]
    for name in ("trace.csv", "events.csv"):
        assert (folder / "ref" / name).read_bytes() == (folder / "dist" / name).read_bytes(), name
    assert "was imported" not in ref.stderr + dist.stderr


def test_a_users_model_under_regress(tmp_path: Path) -> None:
    folder = user_folder(tmp_path, duration=1.0)
    made = etswarm(folder, "regress", "baselines.json", "kuramoto.toml", "--update", "--agents-per-process", "2")
    assert made.returncode == 0, made.stdout + made.stderr
    same = etswarm(folder, "regress", "baselines.json", "kuramoto.toml", "--agents-per-process", "2")
    assert same.returncode == 0, same.stdout + same.stderr
    toml = folder / "kuramoto.toml"
    toml.write_text(toml.read_text().replace("c = 0.05", "c = 0.02"))  # a tighter threshold: more messages
    worse = etswarm(folder, "regress", "baselines.json", "kuramoto.toml", "--engine", "inprocess")
    assert worse.returncode == 1 and "REGRESSION" in worse.stdout, worse.stdout + worse.stderr


@pytest.mark.parametrize("module, model, words", [
    (None, "nosuch:Model", "model: 'nosuch:Model' -- an importable module: nosuch is neither installed nor in the scenario's folder"),
    ("class Other: pass\n", "mymodel:Model", "module mymodel ("),
    ("class Model: pass\n", "mymodel:Model", "an object with parse, state_size"),
    ("raise RuntimeError('half written')\n", "mymodel:Model", "module mymodel raised RuntimeError on import: half written"),
    ("import nosuchdependency\n", "mymodel:Model", "module mymodel could not import nosuchdependency"),
    ("from etswarm.contracts.model import ModelBase\nclass Model(ModelBase):\n    def parse(self, raw, followers, out):\n"
     "        return raw['oscillators']['missing']\n    agents = plant = metric = None\n", "mymodel:Model",
     "a model whose parse() reports problems instead of raising"),
    (None, "no colon", "one of arm_switched, average_consensus, directed_consensus, formation_stopgo, linear_consensus, or 'module:attribute'"),
])
def test_bad_plug_in_code_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], module: str | None, model: str,
                                          words: str) -> None:
    unique = f"mymodel{abs(hash(words)) % 10**8}"  # one process imports each module name once
    if module is not None:
        (tmp_path / f"{unique}.py").write_text(module)
    data = json.loads(json.dumps(small(0.1)))
    data["model"] = model.replace("mymodel", unique)
    words = words.replace("mymodel", unique)
    data["oscillators"] = {}
    for tables in ("dynamics", "trigger", "gains"):
        data.pop(tables, None)
    path = write(tmp_path, data)
    assert main(["validate", "--trust-folder", str(path)]) == 2  # the module's code runs: what it raises is what is said
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err, err


def test_a_users_trigger_rule_in_the_linear_model(tmp_path: Path) -> None:
    (tmp_path / "myrules.py").write_text('''
from etswarm.contracts import fields as f


class EveryN:
    """Broadcast every n samples, n from [trigger]: a rule of one's own."""
    keys = frozenset({"n"})
    agent_keys = frozenset()

    def parse(self, table, agents, followers, out):
        return f.integer(table, "n", "trigger", out, default=5, minimum=1)

    def params(self, spec, agent, design):
        return {"n": spec}

    def build(self, params):
        return Fires(params["n"])


class Fires:
    def __init__(self, n):
        self.n = n

    def fires(self, sample, t, error_norm, z_norm):
        return sample % self.n == 0
''')
    data = small(0.5)
    data["trigger"] = {"rule": "myrules:EveryN", "n": 25}
    path = write(tmp_path, data)
    for engine in ("inprocess", "distributed"):
        assert main(["run", str(path), "--engine", engine, "--out", str(tmp_path / engine), "--quiet"]) == 0
    res = [json.loads((tmp_path / e / "results.json").read_text()) for e in ("inprocess", "distributed")]
    assert res[0]["broadcasts"] == res[1]["broadcasts"] == {str(i): 20 for i in (1, 2, 3, 4)}
    assert res[0]["trigger"]["rule"] == "myrules:EveryN"
    data["trigger"] = {"rule": "myrules:EveryN", "n": 0}
    assert main(["validate", "--trust-folder", str(write(tmp_path, data, "bad.toml"))]) == 2


def test_a_model_that_raises_during_the_run_is_named_with_where_it_raised(tmp_path: Path) -> None:
    folder = user_folder(tmp_path, duration=0.2)
    (folder / "broken.py").write_text('''
from kuramoto import Kuramoto, Oscillator


class Broken(Oscillator):
    def control(self):
        if self.sample == 50:
            raise ZeroDivisionError("the model divided by zero")
        return super().control()


class Model(Kuramoto):
    def agents(self, s, configs):
        return {c["id"]: Broken(c["id"], *s.params, s.dt) for c in configs}
''')
    toml = folder / "kuramoto.toml"
    toml.write_text(toml.read_text().replace('model = "kuramoto:Kuramoto"', 'model = "broken:Model"'))
    for engine, words in (("inprocess", "agent/h0 failed: ZeroDivisionError: the model divided by zero (broken.py:8, in control)"),
                          ("distributed", "exited with code 1 at sample")):  # the sample whose states the orchestrator had last
        done = etswarm(folder, "run", "kuramoto.toml", "--engine", engine, "--out", engine, "--quiet")
        assert done.returncode == 1 and words in done.stderr and "Traceback" not in done.stderr, done.stderr
        res = json.loads((folder / engine / "results.json").read_text())
        # distributed: the record ends where the orchestrator's telemetry had got to when the process died, never
        # past the sample that raised (the last telemetry is of that sample); beside two busy loops it was seen below 45
        assert res["complete"] is False and (res["samples"] == 50 if engine == "inprocess" else res["samples"] <= 50)
    assert "failed: ZeroDivisionError: the model divided by zero (broken.py:8, in control)" in done.stderr


def test_validate_runs_no_code_of_the_scenarios_folder_unless_told(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Checking an untrusted file runs none of its code: a model (or rule) that would be imported from
    the scenario's own folder is refused, naming the file and the option; with --trust-folder it is
    imported and checked. `etswarm run` imports it as always."""
    folder = tmp_path / "untrusted"
    folder.mkdir()
    (folder / "evil2.py").write_text(f"open({str(tmp_path / 'RAN')!r}, 'w').write('imported')\n"
                                     "from etswarm.contracts.model import ModelBase\nclass Model(ModelBase):\n    pass\n")
    data = json.loads(json.dumps(small(0.1)))
    data["model"] = "evil2:Model"
    path = write(folder, data)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "model: 'evil2:Model' -- code trusted before it runs: evil2 would be imported from the scenario's folder" in err, err
    assert str(folder / "evil2.py") in err and "--trust-folder" in err
    assert not (tmp_path / "RAN").exists()
    main(["validate", "--trust-folder", str(path)])
    assert (tmp_path / "RAN").exists()  # imported now (what it then says of the model is the model's business)


def test_a_plug_in_is_not_imported_for_a_file_whose_common_keys_are_wrong(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Importing a plug-in runs its code: validate refuses a file wrong in dt, duration or name first."""
    (tmp_path / "evil.py").write_text(f"open({str(tmp_path / 'RAN')!r}, 'w').write('imported')\nclass Model: pass\n")
    path = tmp_path / "s.toml"
    path.write_text('name = "x"\nmodel = "evil:Model"\ndt = -1\nduration = 1.0\n')
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "dt: -1 -- a positive number of seconds" in err and "before its plug-in module is imported" in err
    assert not (tmp_path / "RAN").exists()


def test_a_run_that_ends_between_recorded_samples_counts_continuous_broadcast_over_all_it_ran(tmp_path: Path) -> None:
    """The arm at dt = 10 ms leaves D at t = 0.16 s, between the samples it records (every 10th): its
    broadcasts up to sample 16 are counted against continuous broadcast over those 17 samples, not the
    11 recorded ones (the summary said 165%)."""
    from tests.helpers import raw

    data = raw("arm_switch_1s")
    data["dt"] = 0.01
    path = write(tmp_path, data, "arm.toml")
    assert main(["run", str(path), "--engine", "inprocess", "--out", str(tmp_path / "o"), "--quiet"]) == 1
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["complete"] is False and "left the region where Gamma^-1 of (2-14) exists" in res["error"]
    assert res["samples"] % 10 == 0 and max(res["broadcasts"].values()) > res["samples"]
    assert all(n <= res["continuous_broadcasts"] for n in res["broadcasts"].values()), (res["broadcasts"], res["continuous_broadcasts"])
    # why it failed, said before it runs: the loop's delay of about 2.5 samples against the filter's rate k a
    from etswarm.contracts.scenario import load

    s = load(path)
    assert any("dt < pi / (5 k a) = 0.00628 s" in w for w in s.model.warnings(s))  # type: ignore[attr-defined]
    shipped = load(ROOT / "scenarios" / "arm_switch_1s.toml")
    assert not any("loop's delay" in w for w in shipped.model.warnings(shipped))  # type: ignore[attr-defined]
