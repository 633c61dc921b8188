"""The command line answers --help, --version and usage errors without JAX; every option's help is one line
with its default; usage errors are one line and exit 2."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

import pytest

from bayesfoot.cli import build_parser, main
from bayesfoot.cli import defaults as d

HEAVY = ("jax", "jaxlib", "numpyro", "arviz", "xarray", "matplotlib", "scipy", "dask", "numpy")
#: the longest one-line help, after the formatter adds its default [characters]
MAX_HELP = 160


def test_building_the_parser_imports_no_jax():
    code = ("import sys, bayesfoot.cli as c; c.build_parser(); "
            f"print(' '.join(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r}))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert out.stdout.strip() == ""


@pytest.mark.parametrize("argv, expected", [(["--version"], "bayesfoot 0.1.0"),
                                            (["sample", "--help"], "--config TOML")])
def test_help_and_version_in_a_fresh_process(argv, expected):
    out = subprocess.run([sys.executable, "-m", "bayesfoot", *argv], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0 and expected in out.stdout


def _parsers(parser: argparse.ArgumentParser):
    """``parser`` and every sub-command parser below it."""
    yield parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in dict.fromkeys(action.choices.values()):
                yield from _parsers(sub)


def _options():
    for parser in _parsers(build_parser()):
        formatter = parser._get_formatter()
        for action in parser._actions:
            if action.option_strings and action.help is not argparse.SUPPRESS and action.dest not in ("help",
                                                                                                       "version"):
                yield parser.prog, action, formatter._expand_help(action)


@pytest.mark.parametrize("command", ["sample", "batch", "fit"])
def test_help_fits_one_screen_with_one_line_per_option(command):
    """At 80 columns: each option and its help on one line, the whole help within 35 lines."""
    out = subprocess.run([sys.executable, "-m", "bayesfoot", command, "--help"], capture_output=True, text=True,
                         timeout=60, env={**os.environ, "COLUMNS": "80"}, check=True).stdout
    lines = out.splitlines()
    options = lines[lines.index("options:") + 1:]
    options = options[:options.index("")] if "" in options else options
    assert len(lines) <= 35 and all(len(line) <= 80 for line in lines), out
    assert len(options) > 5 and all(line.startswith("  -") for line in options), out  # no continuation lines


def test_every_command_is_walked():
    progs = {prog for prog, _, _ in _options()}
    for name in ("sample", "fit", "batch", "sbc", "data simulate", "data import", "frf", "report", "compare",
                 "insole design", "insole identify", "model response"):
        assert f"bayesfoot {name}" in progs


@pytest.mark.parametrize("prog, action, text", [pytest.param(*o, id=f"{o[0]} {o[1].option_strings[-1]}")
                                                for o in _options()])
def test_every_option_has_one_line_of_help_with_its_default(prog, action, text):
    assert text.strip() and "\n" not in text and len(text) <= MAX_HELP, text
    assert "default" in text or action.required, text  # the formatter adds it unless it is None


def test_the_formatter_shows_defaults_as_typed():
    from bayesfoot.cli import ArgumentParser

    p = ArgumentParser(prog="x")
    p.add_argument("--band", nargs=2, type=float, default=(10.0, 100.0), help="band [Hz]")
    p.add_argument("--flag", action="store_true", help="a flag")
    p.add_argument("--areas", nargs="+", default=(), help="areas")
    p.add_argument("--share", type=float, default=0.5, help="share [%%]")
    p.add_argument("--out", help="file (default: computed)")
    p.add_argument("--seed", type=int, default=None, help="seed")
    helps = {a.dest: p._get_formatter()._expand_help(a) for a in p._actions}
    assert helps["band"] == "band [Hz] (default: 10 100)" and helps["flag"] == "a flag (default: off)"
    assert helps["areas"] == "areas (default: none)" and helps["share"] == "share [%] (default: 0.5)"
    assert helps["out"] == "file (default: computed)" and helps["seed"] == "seed"  # None: the help must say it


def test_insole_design_shows_its_defaults():
    design = next(p for p in _parsers(build_parser()) if p.prog == "bayesfoot insole design")
    helps = {a.dest: design._get_formatter()._expand_help(a) for a in design._actions if a.help}
    assert helps["material"].endswith("(default: pu)") and helps["draws"].endswith("(default: 128)")
    assert helps["frequency_weighting"].endswith("(default: none)")


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["sample", "--chains", "two"], "bayesfoot sample: error: argument --chains: invalid int value: 'two' "
                                        "(bayesfoot sample --help)"),
        (["sample", "--strict"], "bayesfoot sample: error: unrecognized arguments: --strict (bayesfoot sample --help)"),
        (["insole", "design", "r.nc", "--weighting", "Wh"], "unrecognized arguments: --weighting Wh"),
        (["fit", "--weighting", "noise"], "unrecognized arguments: --weighting noise"),
        (["batch"], "bayesfoot batch: error: the following arguments are required: --out (bayesfoot batch --help)"),
        (["nonsense"], "bayesfoot: error: argument COMMAND: invalid choice: 'nonsense'"),
    ],
)
def test_usage_errors_are_one_line_and_exit_2(argv, expected, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert len(err.strip().splitlines()) == 1 and expected in err, err


def test_renamed_weighting_options_parse():
    parser = build_parser()
    assert parser.parse_args(["fit", "--residual-weighting", "noise"]).residual_weighting == "noise"
    assert parser.parse_args(["insole", "design", "r.nc", "--frequency-weighting", "Wk"]).frequency_weighting == "Wk"


def test_modulus_errors_are_in_mpa():
    from bayesfoot.cli.insole_cmd import modulus_range_pa
    from bayesfoot.errors import BayesfootError

    assert modulus_range_pa([1.0, 10.0]) == (1e6, 1e7)
    assert modulus_range_pa(None) is None
    with pytest.raises(BayesfootError, match=r"--modulus must be positive and finite \[MPa\], got -1 2$"):
        modulus_range_pa([-1.0, 2.0])
    with pytest.raises(BayesfootError, match=r"MIN <= MAX \[MPa\], got 5 > 2$"):
        modulus_range_pa([5.0, 2.0])


def test_light_constants_agree_with_their_sources():
    from bayesfoot._reference import thesis
    from bayesfoot.data.cohort_config import DEFAULT_SEED, N_SUBJECTS
    from bayesfoot.data.frf import DEFAULT_OVERLAP
    from bayesfoot.design.materials import CATALOGUE, CONTACT_AREA_M2
    from bayesfoot.design.weighting import WEIGHTINGS
    from bayesfoot.inference import config
    from bayesfoot.models import POSTURES, list_models
    from bayesfoot.orchestration.batch import BATCH_POSTURES

    assert d.POSTURES == POSTURES and d.BATCH_POSTURES == BATCH_POSTURES
    assert set(d.MODELS) == set(list_models()) and d.DEFAULT_MODEL == config.RunConfig().model
    assert (d.SYNTHETIC_SEED, d.SYNTHETIC_SUBJECTS, d.WELCH_OVERLAP) == (DEFAULT_SEED, N_SUBJECTS, DEFAULT_OVERLAP)
    assert d.FREQUENCY_WEIGHTINGS == WEIGHTINGS and d.MATERIALS == (*CATALOGUE, "direct")
    assert [round(1e4 * a, 9) for a in CONTACT_AREA_M2.tolist()] == list(d.CONTACT_AREA_CM2)
    assert d.COHORT_MASS_KG == thesis()["cohort"]["mass_kg"]["mean"]


def test_sample_defaults_are_the_run_configs():
    from bayesfoot.cli.sample_cmd import run_config_from_args
    from bayesfoot.inference import RunConfig

    args = build_parser().parse_args(["sample"])
    assert run_config_from_args(args, args.posture) == RunConfig()
