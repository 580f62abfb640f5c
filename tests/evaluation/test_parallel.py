"""Worker processes change where the evaluation's chunks and projections run, never what they give: real spawned
processes, the tiny model, real PhysDiff projections in MuJoCo, compared bit for bit with the same work done here."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from simdiff.errors import ConfigError
from simdiff.evaluation.parallel import Workers, default_processes, usable_cores
from simdiff.evaluation.evaluator import load_evaluator
from simdiff.evaluation.protocol import EvalConfig, Generator, _Run, joints_of, run_evaluation, tracked_rate

PROMPTS = ["a person walks forward.", "a person jumps up high.", "a person squats twice."]
LENGTHS = [48, 20, 36]


@pytest.fixture(scope="module")
def workers(tiny_model, one_thread):
    with Workers(tiny_model, guidance=2.5, chunk=1, processes=2, torch_threads=1) as pool:
        yield pool


def test_a_set_sampled_in_workers_equals_the_set_sampled_here(tiny_model, workers):
    here, wall_here = Generator(tiny_model, chunk=1).run_set(PROMPTS, LENGTHS, "ddim:5", 1.0, seed=3)
    there, wall_there = Generator(tiny_model, chunk=1, workers=workers).run_set(PROMPTS, LENGTHS, "ddim:5", 1.0,
                                                                                 seed=3)
    assert [f.shape for f in there] == [(48, 263), (20, 263), (36, 263)]  # input order, not cost order
    for a, b in zip(here, there):
        np.testing.assert_array_equal(a, b)
    assert wall_here > 0 and wall_there > 0


def test_a_physdiff_set_goes_on_from_chains_kept_in_other_processes(tiny_model, workers):
    whole, _ = Generator(tiny_model, chunk=1).run_set(PROMPTS[:2], [20, 24], "ddim:6", 0.0, seed=2, physdiff="fast")
    gen = Generator(tiny_model, chunk=1, workers=workers)
    plain, _ = gen.set_chunks(PROMPTS[:2], [20, 24], "ddim:6", 0.0, seed=2)
    projected, where = gen.set_chunks(PROMPTS[:2], [20, 24], "ddim:6", 0.0, seed=2, physdiff="fast")
    _, resumed = gen.sample_sets([plain, projected])
    assert [r.shared_steps for r in resumed] == [2, 2]  # ddim:6 keeps its chain before index 3, in the workers
    for a, b in zip(whole, gen.in_input_order(where, resumed)):
        np.testing.assert_array_equal(a, b)
    assert gen.projections == 8  # 2 samples x End4/Space1, counted here


def test_tables_measured_in_workers_equal_the_tables_measured_here(tiny_model, tiny_library, workers):
    config = EvalConfig.quick(physdiff_samples=2, tracked_samples=2, alphas=(0.5, 1.0), chunk=8)
    evaluator = load_evaluator()
    here, there = (_Run(tiny_model, tiny_library, config, evaluator, None, workers=w) for w in (None, workers))
    for rows_here, rows_there in ((here.table1(), there.table1()), (here.table2(), there.table2())):
        assert [r.method for r in rows_there] == [r.method for r in rows_here]  # in table order
        for a, b in zip(rows_here, rows_there):
            assert dataclasses.replace(a, wall_s=0.0) == dataclasses.replace(b, wall_s=0.0), a.method
    assert [r.tracked_n for r in here.table1()] == [2, 2, 2, 2]


def test_a_variant_model_samples_in_workers_as_it_does_here(tiny_model, tiny_categorical, one_thread):
    """The categorical variant travels to the workers beside the main model (Table 1's binary rows run there)."""
    variants = {"categorical": tiny_categorical}
    here = Generator(tiny_model, chunk=1, variants=variants)
    chunks, where = here.set_chunks(PROMPTS, LENGTHS, "ddim:5", 1.0, seed=5, variant="categorical")
    with Workers(tiny_model, guidance=2.5, chunk=1, processes=2, torch_threads=1, variants=variants) as pool:
        there = Generator(tiny_model, chunk=1, workers=pool, variants=variants)
        for a, b in zip(here.in_input_order(where, here.run_chunks(chunks)),
                        there.in_input_order(where, there.run_chunks(chunks))):
            np.testing.assert_array_equal(a, b)


def test_tracked_rate_in_workers_equals_the_rate_here(tiny_model, workers):
    feats, _ = Generator(tiny_model, chunk=1).run_set(PROMPTS[:2], [40, 40], "ddim:5", 0.0, seed=0)
    motions = joints_of(feats)
    motions.append(np.zeros((40, 22, 3), dtype=np.float32))  # not a skeleton: refused, in either place
    assert tracked_rate(motions, "fast", workers=workers) == tracked_rate(motions, "fast")


def test_process_counts(tiny_model, tiny_library):
    assert default_processes(1) == usable_cores() >= 1
    assert default_processes(usable_cores() + 1) == 1
    with pytest.raises(ConfigError, match="workers"):
        run_evaluation(tiny_model, tiny_library, workers=0)
