"""Suite-wide collection rules (tests/ and notebooks/): the notebooks and the tests of SLOW belong
to the slow tier (beside the files marked slow as a whole: the CLI and fault subprocesses, Warp,
sharding), the files of LONGEST_SLOW and LONGEST run first, and tests marked multihost are
deselected unless the -m expression names them (`pytest -m multihost tests/test_sharding.py`).
Every program compiles at XLA's level 0 (XLA_FLAGS, below)."""

import collections
import os

import pytest

# Every program of a test process (and of the commands and notebooks it starts, which inherit the
# environment) compiles at XLA's backend level 0 on the CPU: what the runner gives a program of a
# test's size anyway (evoloco.programs.cpu_options: BRIEF_WORK creature-steps or fewer, or host
# physics), now also the tests' own jits. 3-4x less compile, code 2x slower: the suite compiles far
# more than it runs (benchmarks/NOTES.md, "The suite at level 0"). A level set in XLA_FLAGS wins.
os.environ.setdefault(
    "XLA_FLAGS", "--xla_force_host_platform_device_count=1 --xla_backend_optimization_level=0"
)

# Tests that build and run studies or compile MJX-JAX's step: tens of seconds each on 2 cores
# (benchmarks/results/test_tiers_cpu.json has every test's time). Node ids, or their beginnings.
SLOW = (
    "tests/test_sweep_program.py::test_a_sweep_",  # whole sweeps through the runner, twice
    "tests/test_algorithms.py::test_zdt1_hypervolume_close_to_nsga2",
    "tests/test_algorithms_de.py::test_selection_of_each_algorithm",
    "tests/test_algorithms_de.py::test_selection_matches_brute_force",
    "tests/test_algorithms_de.py::test_spann_keeps_a_16_point_front_at_population_30",
    "tests/test_algorithms_de.py::test_spann_thins_a_front_that_fills_the_population",
    "tests/test_algorithms.py::test_zdt1_bounds_rates_and_thinning",
    "tests/test_algorithms.py::test_two_values_of_a_numeric_option_run_through_one_program",
    "tests/test_algorithms.py::test_params_vmap_like_seeds",
    "tests/test_algorithms.py::test_the_package_example_runs_and_asks_and_tells_like_generation",
    "tests/test_algorithms_de.py::test_pde_child_enters_only_if_it_dominates_its_main_parent",
    "tests/test_algorithms_operators.py::test_clip_absorbs_rates_at_zero",
    "tests/test_algorithms_de.py::test_sde_ignores_second_objective",
    "tests/test_algorithms_operators.py::test_default_rule_brings_rates_back_from_zero",
    "tests/test_algorithms_de.py::test_no_recompile_for_same_shapes",
    "tests/test_imports.py::test_an_absent_optional_warp_says_nothing_unless_asked",
    "tests/test_physics.py::test_model_names_and_order",
    "tests/test_runner.py::test_cpu_compile_level_follows_the_work",
    "tests/test_baselines.py::test_zdt1_hypervolume_close_to_pymoo",
    "tests/test_baselines.py::test_next_population_is_the_reference_selection",
    "tests/test_baselines.py::test_vmapped_lanes_equal_single_runs",
    "tests/test_baselines.py::test_study_",
    "tests/test_evosax.py::test_study_",
    "tests/test_evosax.py::test_cost_section_tests_spann_against_an_evosax_strategy",
    "tests/test_evosax.py::test_switches_on_or_evolved_from_extra_parameters",
    "tests/test_evosax.py::test_two_values_of_a_numeric_option_run_through_one_program",
    "tests/test_evosax.py::test_every_strategy_runs_and_its_archive_never_worsens",
    "tests/test_mujoco_rollout.py::test_a_study_runs_on_it_from_the_command_line",
    "tests/test_physics.py::test_mjx_",
    "tests/test_physics_config.py::test_a_run_enters_the_physics_once",
    "tests/test_runner.py::test_a_resume_under_other_physics_libraries_is_refused",
    "tests/test_study.py::test_history_shapes",
    "tests/test_study.py::test_best_f1_never_drops_and_rises_for_every_algorithm",
    "tests/test_study.py::test_seeds_pair_up_across_experiments",
    "tests/test_study.py::test_rates_stay_in_unit_interval",
    "tests/test_study.py::test_rate_shares_of_the_final_population",
    "tests/test_study.py::test_chunked_run_equals_one_run_and_does_not_compile_again",
    "tests/test_study.py::test_best_genomes",
    "tests/test_study.py::test_repeated_evaluations_aggregate_the_copies",
    "tests/test_tables.py::test_tiny_thesis_small_report_has_every_table",
)

# The fast tier's longest files, longest first (benchmarks/results/test_tiers_fast_cpu.json), run
# before the others, which follow by their number of tests, most first. xdist hands whole files to
# its workers in the order collected (`--dist loadfile --no-loadscope-reorder`, pyproject): its
# own order, by the number of tests alone, started files of few long tests (the golden resume's
# study) last, and one worker worked on while the other idled.
LONGEST = (
    "tests/test_sweep_program.py",
    "tests/test_golden.py",
    "tests/test_evosax.py",
    "tests/test_algorithms_de.py",
    "tests/test_baselines.py",
    "tests/test_rollout.py",
    "tests/test_algorithms_operators.py",
    "tests/test_logs.py",
    "tests/test_mujoco_c.py",
    "tests/test_pareto.py",
)


# The slow tier's longest files, slow as a whole (the full suite's times, test_tiers_cpu.json):
# they go first when selected, ahead of LONGEST, so that no worker is left with one at the end.
LONGEST_SLOW = (
    "tests/test_cli.py",
    "tests/test_cli_runs.py",
    "tests/test_warp.py",
    "tests/test_faults.py",
    "tests/test_sharding.py",
)


@pytest.hookimpl(tryfirst=True)
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        if item.path.suffix == ".ipynb" or item.nodeid.startswith(SLOW):
            item.add_marker(pytest.mark.slow)
    tests = collections.Counter(item.nodeid.partition("::")[0] for item in items)
    first = {name: rank for rank, name in enumerate(LONGEST_SLOW + LONGEST)}

    def order(item: pytest.Item) -> tuple[int, int]:  # stable: a file's tests stay together
        file = item.nodeid.partition("::")[0]
        return first.get(file, len(first)), -tests[file]

    items.sort(key=order)
    if "multihost" in (config.option.markexpr or ""):
        return
    kept = [item for item in items if item.get_closest_marker("multihost") is None]
    if len(kept) < len(items):
        config.hook.pytest_deselected(items=[i for i in items if i not in kept])
        items[:] = kept
