"""simdiff.prompt_coverage with the real MiniLM encoder: the bundled index tells the library's motions from ones it
lacks, an index is built from a dataset's captions, and generate() says so for an unknown prompt."""
from __future__ import annotations

import json

import numpy as np
import pytest

from simdiff.prompt_coverage import CAPTIONS_FILE, COVERAGE_THRESHOLD, CaptionIndex, build_caption_index, \
    coverage_warning
from simdiff.text import load_text_encoder


@pytest.fixture(scope="module")
def minilm():
    return load_text_encoder("all-minilm-l6-v2")


def _embedding(encoder, prompt):
    return encoder.encode([prompt])[0].float().numpy()


def test_the_bundled_index_knows_the_librarys_motions_and_names_the_nearest_for_others(minilm):
    from simdiff.model_registry import available_models

    index = CaptionIndex.load(available_models()["simdiff-small"].parent / CAPTIONS_FILE)
    assert index.text_encoder == "all-minilm-l6-v2" and len(index.captions) > 2000
    assert index.embeddings.dtype == np.float16 and len(set(index.families)) == 25
    for known in ("a person jumps forward", "a person walks slowly forward", "a man hops on his left foot",
                  "a person boxes"):
        assert coverage_warning(known, _embedding(minilm, known), index, "simdiff-small") is None, known
    for unknown in ("a person does a backflip", "a person sits down", "a person swims", "x"):
        text = coverage_warning(unknown, _embedding(minilm, unknown), index, "simdiff-small")
        assert text is not None and "unlike every caption simdiff-small was trained on" in text, unknown
        assert f"< {COVERAGE_THRESHOLD}" in text and "family" in text


def test_an_index_built_from_a_dataset_finds_each_of_its_captions(minilm, tmp_path):
    data = tmp_path / "data"
    (data / "texts").mkdir(parents=True)
    (data / "meta").mkdir()
    captions = {"a": ["a person waves with the right hand.#a/DET#0.0#0.0", "someone waves.#x#0.0#0.0"],
                "b": ["a person does a squat.#a/DET#0.0#0.0"], "c": ["a person waves with the right hand.#a#0#0"]}
    for clip_id, lines in captions.items():
        (data / "texts" / f"{clip_id}.txt").write_text("\n".join(lines) + "\n")
    (data / "meta" / "a.json").write_text(json.dumps({"family": "wave"}))
    (data / "train.txt").write_text("a\nb\nc\n")
    index = CaptionIndex.load(build_caption_index(data, minilm, tmp_path / CAPTIONS_FILE))
    assert list(index.captions) == ["a person does a squat.", "a person waves with the right hand.", "someone waves."]
    assert list(index.families) == ["", "wave", "wave"]  # the first clip that says a caption gives its family
    similarity, caption, family = index.nearest(_embedding(minilm, "someone waves."))
    assert caption == "someone waves." and family == "wave" and similarity == pytest.approx(1.0, abs=2e-3)
    with pytest.raises(Exception, match="another text encoder"):
        index.nearest(np.ones(16))


def test_generate_warns_of_a_prompt_its_model_never_saw(minilm, tmp_path):
    from simdiff.generation import generate, load_model
    from tests.conftest import shared_path
    from tests.watcher.tiny_model import NAME, write_tiny_model

    model_dir = write_tiny_model(tmp_path / "models", shared_path("humanml3d")) / NAME
    data = tmp_path / "data"
    (data / "texts").mkdir(parents=True)
    (data / "texts" / "0.txt").write_text("a person jumps forward.#a#0.0#0.0\n")
    (data / "train.txt").write_text("0\n")
    build_caption_index(data, minilm, model_dir / CAPTIONS_FILE)
    model = load_model(model_dir / "model.pt")
    kw = dict(seconds=0.5, sampler="ddim:2", model=model)
    assert not generate("a person jumps forward", **kw)[0].meta.get("warnings")
    warned = generate("a person plays the cello", **kw)[0].meta["warnings"]
    assert len(warned) == 1 and "nearest: 'a person jumps forward.'" in warned[0]


def test_an_adapter_only_model_uses_its_backbones_index():
    from simdiff.generation import load_model

    binary = load_model("simdiff-small-binary")
    assert binary.checkpoint.kind == "adapters" and binary.caption_index is not None
    assert len(binary.caption_index.captions) == len(load_model("simdiff-small").caption_index.captions)
