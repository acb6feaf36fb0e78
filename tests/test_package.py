"""What a new user meets first: the license, the citation, `evoloco --version`, the help texts,
and the names things print as."""

import importlib.metadata
import re
from pathlib import Path

import yaml

from evoloco import cli, controllers, runner

REPO = Path(__file__).resolve().parent.parent


def _help(*argv: str) -> str:
    parser = cli._build_parser()
    if not argv:
        return parser.format_help()
    sub = next(a for a in parser._actions if a.dest == "command")
    return sub.choices[argv[0]].format_help()


def test_the_license_is_apache_2_as_jax_ships_it():
    jax_license = importlib.metadata.distribution("jax").read_text("licenses/LICENSE")
    assert jax_license and "Apache License\n                           Version 2.0" in jax_license
    assert (REPO / "LICENSE").read_text() == jax_license


def test_the_citation_names_the_software_and_the_thesis():
    cff = yaml.safe_load((REPO / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["type"] == "software"
    assert cff["license"] == "Apache-2.0" and cff["version"] == importlib.metadata.version(
        "evoloco"
    )
    (thesis,) = cff["references"]
    assert thesis["title"] == "Pareto Multi-Objective Evolution of Legged Embodied Organisms"
    assert thesis["type"] == "thesis" and thesis["year"] == 2003
    assert thesis["authors"] == [{"family-names": "Teo", "given-names": "J."}]
    assert "UNSW@ADFA" in thesis["institution"]["name"]


def test_version_is_one_plain_line(capsys):
    assert cli.main(["--version"]) == 0
    (line,) = capsys.readouterr().out.splitlines()
    assert line.startswith(f"evoloco {importlib.metadata.version('evoloco')} (Python 3.")
    for dist in ("jax", "mujoco", "mujoco-mjx"):
        assert f"{dist} {importlib.metadata.version(dist)}" in line
    assert "{" not in line


def test_help_promises_bit_for_bit_only_on_the_cpus_c_physics():
    for text in (_help(), _help("evolve"), _help("study")):
        flat = " ".join(text.split())
        for claim in re.findall(r"[^.]*bit for bit[^.]*", flat):
            assert "C physics" in claim and "not on a GPU" in claim, claim
    assert "a few minutes" not in _help() + _help("evolve")


def test_report_help_names_every_plot_a_report_writes():
    """The plots of a committed report (docs/quick_run/plots, written by `evoloco report`)."""
    written = sorted(p.name for p in (REPO / "docs" / "quick_run" / "plots").glob("*.png"))
    named = sorted(set(re.findall(r"plots/(\w+\.png)", _help("report"))))
    assert named == written and len(written) == 5


def test_every_reproduce_option_has_help():
    parser = next(a for a in cli._build_parser()._actions if a.dest == "command")
    options = parser.choices["reproduce"]._actions
    assert all(a.help for a in options if a.option_strings), [
        a.option_strings for a in options if not a.help
    ]
    assert "benchmarks/replay_c.py" in " ".join(_help("reproduce").split())


def test_architectures_print_as_configs_name_them():
    for t in controllers.NNType:
        assert str(t) == f"{t}" == controllers.ARCHITECTURES[t] == f"NNType{int(t)}"
    assert int(controllers.NNType.TYPE3) == 3 and controllers.NNType.TYPE3 == 3


def test_chunk_programs_are_named_in_good_grammar():
    assert runner.chunk_name(1) == "1 generation"
    assert [runner.chunk_name(n) for n in (2, 10)] == ["2 generations", "10 generations"]
