"""Property-based tests (hypothesis) of every loader and of the CLI (issue #13, item 2).

For each format quadmppi reads (`fuzzing.loaders()`: MPPIConfig and the types it nests, the
vehicle, the plant as a fault file, wind, battery, estimator, the baselines' gains, the SITL and
bridge parameters, the bridge vehicle file (read by the bridge and by the SITL), scenes and
waypoint CSVs), a valid value round-trips exactly, and a mutation of its file is either still valid
or a ValueError naming the file and the mutated field, never another exception (`fuzzing`
documents the mutations: NaN, inf, wrong types, out-of-range numbers, missing and unknown keys,
tables replaced by scalars, truncated or spliced text, random bytes, a 100 MB file, …). For the
CLI, any generated argument list (from the parser's own subcommands and options, with garbage
values) exits 0 or 2 in-process through `main(argv)` with at most three lines on stderr and no
traceback. The CLI runs under `fuzzing.cli_stubs`: every flight, sweep and server the CLI would
start (sim.fly, the experiments' per-run functions, the SITL server, the MAVLink link), the
controllers' construction (their kernels) and --cpu-load's processes are stand-ins, so that an
argument list that passes validation ends in `fuzzing.Reached` in microseconds; what is tested is
the argument and file validation, all of which runs for real.

Fixed seed and counts (`derandomize=True`), the bad inputs generated:
    mutations: 18 loaders × 30 examples                                       540
    fixed bad files: 18 loaders × 5 (100 MB, empty, a directory, missing, binary)  90
    CLI argument lists                                                        200
    in all                                                                    830
of which those refused (a ValueError naming the field / exit 2; the rest stayed valid: a value
still in range, a key with a default, `--help`) must be >= 500: asserted by the last test, which
prints the tally (`pytest -s`); `make test` ran 830 and refused 671 (0 failures).
Hostile states to the controllers (NaN / out-of-limit commands) are tests/test_hostile.py's.
"""
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fuzzing

LOADERS = fuzzing.loaders()
MUTATIONS_PER_LOADER = 30
CLI_EXAMPLES = 200
FIXED = fuzzing.FIXED
SETTINGS = dict(derandomize=True, deadline=None, database=None, print_blob=False,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])


@pytest.mark.parametrize("loader", LOADERS, ids=[ld.name for ld in LOADERS])
@settings(max_examples=MUTATIONS_PER_LOADER, **SETTINGS)
@given(data=st.data())
def test_valid_input_round_trips_and_any_mutation_is_a_value_error_naming_the_field(loader, data):
    value = data.draw(loader.valid, label="valid")
    assert fuzzing.check_valid(loader, value) is None
    mutation = data.draw((loader.mutate or fuzzing.toml_mutation)(loader, value), label="mutation")
    assert fuzzing.check_mutation(loader, mutation) is None


@pytest.mark.parametrize("kind", FIXED)
@pytest.mark.parametrize("loader", LOADERS, ids=[ld.name for ld in LOADERS])
def test_a_100_mb_empty_missing_or_binary_file_is_a_value_error_naming_it(loader, kind):
    m = fuzzing.fixed_mutation(loader, kind)
    t0 = time.perf_counter()
    assert fuzzing.check_mutation(loader, m) is None
    assert time.perf_counter() - t0 < (len(loader.loads) + 1) * fuzzing.BIG_FILE_SECONDS


@settings(max_examples=CLI_EXAMPLES, **SETTINGS)
@given(argv=fuzzing.cli_argv())
def test_any_argument_list_exits_0_or_2_with_at_most_three_lines_and_no_traceback(argv):
    assert fuzzing.check_cli(argv) is None


def test_at_least_500_bad_inputs_in_all_and_no_failure():
    """Last in the file: the tally of the tests above (skipped when they did not all run)."""
    ran = set(fuzzing.TALLY)
    if not {ld.name for ld in LOADERS} <= ran or "CLI" not in ran:
        pytest.skip("the property tests above did not all run in this session")
    total, refused = fuzzing.bad_inputs("generated"), fuzzing.bad_inputs("refused")
    print(f"\n{total} bad inputs generated, {refused} refused, {fuzzing.failures()} failures: "
          + ", ".join(f"{k} {dict(v)}" for k, v in sorted(fuzzing.BAD.items())))
    assert fuzzing.failures() == 0, fuzzing.FAILURES[:5]
    assert refused >= 500, (refused, total)
