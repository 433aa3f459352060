"""The shared ``--config`` option: repeated files layer as repeated ``--params-file``; bad files name the problem."""

import argparse

import pytest

from pantograph_control.core.schema import ConfigError
from pantograph_control.tools.config_args import add_config_argument, config_paths, settings_from_args


def _parser():
    parser = argparse.ArgumentParser(prog="tool")
    add_config_argument(parser)
    return parser


def test_no_config_is_the_package_default():
    args = _parser().parse_args([])
    assert config_paths(args) == ()
    assert settings_from_args(args).rates.control_hz == 1000.0


def test_repeated_config_layers_later_files_over_earlier(tmp_path):
    base, overlay = tmp_path / "base.yaml", tmp_path / "overlay.yaml"
    base.write_text("/**:\n  ros__parameters:\n    rates:\n      control_hz: 500.0\n      physics_hz: 1000.0\n")
    overlay.write_text("/**:\n  ros__parameters:\n    rates:\n      control_hz: 250.0\n")
    args = _parser().parse_args(["--config", str(base), "--config", str(overlay)])
    assert config_paths(args) == (str(base), str(overlay))
    assert settings_from_args(args).rates.control_hz == 250.0
    assert settings_from_args(_parser().parse_args(["--config", str(base)])).rates.control_hz == 500.0


def test_an_overlay_without_config_layers_over_the_package_default(tmp_path):
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text("/**:\n  ros__parameters:\n    rates:\n      control_hz: 250.0\n")
    default = settings_from_args(_parser().parse_args([]))
    layered = settings_from_args(_parser().parse_args([]), overlay)
    assert layered.rates.control_hz == 250.0
    assert layered.rates.physics_hz == default.rates.physics_hz  # the package file's, not the schema default


def test_bad_file_raises_or_exits_with_its_message(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    rates:\n      control_hz: -1.0\n")
    parser = _parser()
    args = parser.parse_args(["--config", str(bad)])
    with pytest.raises(ConfigError, match="control_hz"):
        settings_from_args(args)
    with pytest.raises(SystemExit):
        settings_from_args(args, parser=parser)
    assert "control_hz" in capsys.readouterr().err


def test_a_missing_file_exits_naming_the_option_and_the_file(tmp_path, capsys):
    parser = _parser()
    missing = tmp_path / "nope.yaml"
    with pytest.raises(SystemExit):
        settings_from_args(parser.parse_args(["--config", str(missing)]), parser=parser)
    assert f"--config {missing}: cannot read it (No such file or directory)" in capsys.readouterr().err


@pytest.mark.parametrize("module, argv, message", [
    ("pantograph_control.tools.simulate", ["--duration", "-1"], "--duration: -1: expected a value > 0 s"),
    ("pantograph_control.tools.simulate", ["--noise-std", "-1"], "--noise-std: -1: expected a value >= 0 m"),
    ("pantograph_control.tools.simulate", ["--settle", "nan"], "--settle: nan: expected a value >= 0 s"),
    ("pantograph_control.tools.simulate", ["--substeps", "0"], "--substeps: 0: expected a value >= 1"),
    ("pantograph_control.tools.simulate", ["--substeps", "2.5"], "--substeps: '2.5' is not an integer"),
    ("pantograph_control.tools.report.cli", ["x", "--out", "y", "--transient-s", "-1"],
     "--transient-s: -1: expected a value >= 0 s"),
    ("pantograph_control.tools.report.cli", ["x", "--out", "y", "--end-s", "0"], "--end-s: 0: expected a value > 0 s"),
])
def test_out_of_range_numbers_are_refused_naming_the_flag(module, argv, message, capsys):
    import importlib

    with pytest.raises(SystemExit) as stop:
        importlib.import_module(module).main(argv)
    assert stop.value.code == 2
    assert message in capsys.readouterr().err
