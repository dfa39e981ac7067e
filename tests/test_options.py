"""Settings by dotted name: ``warp-pcisph run --set KEY=VALUE`` reaches every scalar option, parsed by
the field's type and validated as the Python API validates it; geometry is not a setting."""

import pytest

import warp_pcisph as wps
from warp_pcisph.cli import main
from warp_pcisph.sim.options import set_setting, settings


def test_every_option_group_is_reachable():
    keys = settings(wps.load_scene("hydrostatic_tank"))
    for key in ("spacing", "gravity", "method", "pcisph.eta", "pcisph.warm_start", "wcsph.stiffness", "boundary.model",
                "boundary.pressure", "time.dt", "time.cfl", "settle.duration", "settle.mode", "reorder_interval",
                "allow_escape"):
        assert key in keys, key
    assert not any(k.startswith(("tank", "fluid_blocks", "obstacles", "emitters", "sinks", "motions", "dim"))
                   for k in keys)


def test_values_are_parsed_by_the_fields_type():
    sc = wps.load_scene("hydrostatic_tank")
    for key, text in (("pcisph.eta", "0.005"), ("settle.duration", "0"), ("pcisph.min_iterations", "4"),
                      ("allow_escape", "true"), ("time.dt", "1e-4"), ("gravity", "0,-9.8,0"),
                      ("boundary.pressure", "mirror"), ("pcisph.stiffness_cap", "off")):
        set_setting(sc, key, text)
    assert (sc.pcisph.eta == 0.005 and sc.settle.duration == 0.0 and sc.pcisph.min_iterations == 4
            and sc.allow_escape is True)
    assert (sc.time.dt == 1e-4 and sc.gravity == (0.0, -9.8, 0.0) and sc.boundary.pressure == "mirror"
            and sc.pcisph.stiffness_cap is False)
    set_setting(sc, "time.dt", "none")
    assert sc.time.dt is None
    sc.validate()


@pytest.mark.parametrize("key, text, message", [
    ("pcisph.etaa", "1", "pcisph.etaa: not a setting of pcisph (settings: delta, error, eta,"),
    ("pcisph", "1", "pcisph: a group of settings; set one of its fields"),
    ("pcisph.eta", "abc", "pcisph.eta: expected a finite number, got 'abc'"),
    ("pcisph.min_iterations", "2.5", "pcisph.min_iterations: expected an integer, got '2.5'"),
    ("allow_escape", "maybe", "allow_escape: expected true or false, got 'maybe'"),
    ("gravity", "0,nan,0", "gravity: expected comma-separated numbers"),
    ("tank.lo", "0,0,0", "tank: not a group of settings (the scene script builds it)"),
    ("dim", "2", "dim: not a setting"),
    ("obstacles", "x", "obstacles: not a setting (the scene script builds it)"),
])
def test_bad_settings_name_the_key(key, text, message):
    with pytest.raises(wps.InputError) as err:
        set_setting(wps.load_scene("obstacle"), key, text)
    assert str(err.value).startswith(message)


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_the_command_line_sets_and_lists(capsys):
    code, out, err = _run(capsys, "run", "hydrostatic_tank", "--set", "settle.duration=0", "--set", "pcisph.eta=0.005",
                          "--settings")
    assert code == 0 and err == ""
    lines = dict(line.split(" = ", 1) for line in out.splitlines())
    assert lines["settle.duration"] == "0.0" and lines["pcisph.eta"] == "0.005" and lines["gravity"] == "0,-9.81,0"


@pytest.mark.parametrize("argv, message", [
    (["--set", "pcisph.eta=-1"], "warp-pcisph: error: pcisph.eta: must be > 0, got -1.0"),
    (["--set", "settle"], "warp-pcisph: error: argument --set: expected KEY=VALUE"),
    (["--set", "nope=1"], "warp-pcisph: error: nope: not a setting of the scene"),
])
def test_a_bad_setting_is_one_line_and_exit_2(capsys, tmp_path, argv, message):
    code, out, err = _run(capsys, "run", "hydrostatic_tank", "--out", str(tmp_path / "x.usd"), *argv)
    assert code == 2 and err.startswith(message) and err.count("\n") == 1
    assert not list(tmp_path.iterdir())


def test_set_cannot_change_a_resumed_run(capsys, tmp_path):
    ckpt = tmp_path / "x.usd.checkpoint"
    ckpt.write_bytes(b"")
    code, _, err = _run(capsys, "run", "--resume", str(ckpt), "--set", "pcisph.eta=0.005")
    assert code == 2 and "--set: cannot be combined with --resume" in err
