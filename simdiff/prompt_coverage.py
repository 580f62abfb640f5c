"""Does a model know the motion a prompt asks for? The nearest of its training captions, in its text encoder's space.

A text-to-motion model trained on a small library answers every prompt with some motion: asked for a backflip or
for sitting down, the bundled model (25 families of motion, docs/library.md) stands or walks, with nothing to say
that it did not understand. A model folder may hold ``captions.npz``: the unique captions of its training split,
embedded by the model's own text encoder (unit vectors, float16). :func:`coverage_warning` compares a prompt's
embedding with them and, below :data:`COVERAGE_THRESHOLD` cosine, says which caption came closest.

The threshold, measured on the bundled model (MiniLM, 2,157 train captions): the test split's 161 captions that
are not in the train split all lie at 0.90 or above (5th percentile 0.92), and paraphrases such as "a person
boxes" (0.85) or "a person walks" (0.88) above 0.8, while prompts for motions the library lacks lie at 0.73 or below
("a person runs in a circle" 0.73, "a person sits down" 0.64, "a person does a backflip" 0.62, "x" 0.20).
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from simdiff.errors import ConfigError, MissingAssetError

#: File name of a model folder's caption index.
CAPTIONS_FILE = "captions.npz"
#: Cosine similarity to the nearest training caption below which a prompt is reported as unknown (see above).
COVERAGE_THRESHOLD = 0.8
_BATCH = 256  # captions per encoder call when building


@dataclasses.dataclass(frozen=True, eq=False)
class CaptionIndex:
    """Training captions, their motion family ("" when unknown) and unit embeddings (N, D) float16."""

    captions: np.ndarray
    families: np.ndarray
    embeddings: np.ndarray
    text_encoder: str

    @classmethod
    def load(cls, path: str | Path) -> "CaptionIndex":
        path = Path(path)
        if not path.is_file():
            raise MissingAssetError(f"caption index: {path} does not exist")
        with np.load(path, allow_pickle=False) as data:
            index = cls(data["captions"], data["families"], data["embeddings"], str(data["text_encoder"]))
        if not (len(index.captions) == len(index.families) == len(index.embeddings) > 0):
            raise ConfigError(f"caption index: {path} holds mismatched or empty arrays")
        return index

    def nearest(self, embedding: Any) -> tuple[float, str, str]:
        """(cosine similarity, caption, family) of the training caption nearest to one prompt embedding (D,)."""
        e = np.asarray(embedding, dtype=np.float32).reshape(-1)
        if e.shape[0] != self.embeddings.shape[1]:
            raise ConfigError(f"caption index: a {e.shape[0]}-d embedding against {self.embeddings.shape[1]}-d "
                              "captions (another text encoder?)")
        sims = self.embeddings.astype(np.float32) @ (e / max(float(np.linalg.norm(e)), 1e-12))
        j = int(np.argmax(sims))
        return float(sims[j]), str(self.captions[j]), str(self.families[j])


def coverage_warning(prompt: str, embedding: Any, index: CaptionIndex, model: str) -> str | None:
    """A sentence for a prompt unlike every training caption of ``model`` (None when one is near enough)."""
    similarity, caption, family = index.nearest(embedding)
    if similarity >= COVERAGE_THRESHOLD:
        return None
    kind = f", {family.replace('_', ' ')} family" if family else ""
    return (f"the prompt is unlike every caption {model} was trained on (nearest: {caption!r}{kind}, cosine "
            f"{similarity:.2f} < {COVERAGE_THRESHOLD}): expect the motion it knows nearest, not necessarily what was "
            "asked")


def build_caption_index(dataset: str | Path, text_encoder: Any, out: str | Path, split: str = "train") -> Path:
    """Embed the unique captions of ``dataset``'s ``split`` (HumanML3D layout: ``<split>.txt``, ``texts/<id>.txt``;
    the family from ``meta/<id>.json`` where the built-in library has one) with ``text_encoder`` (``encode(list of
    str) -> [N, D]`` and ``name``) and write the index to ``out``."""
    root = Path(dataset)
    ids_file = root / f"{split}.txt"
    if not ids_file.is_file():
        raise MissingAssetError(f"caption index: {ids_file} does not exist")
    seen: dict[str, str] = {}
    for clip_id in ids_file.read_text().split():
        text_file = root / "texts" / f"{clip_id}.txt"
        if not text_file.is_file():
            continue
        meta = root / "meta" / f"{clip_id}.json"
        family = json.loads(meta.read_text()).get("family", "") if meta.is_file() else ""
        for line in text_file.read_text(encoding="utf-8").splitlines():
            caption = line.split("#")[0].strip()
            if caption:
                seen.setdefault(caption, family)
    if not seen:
        raise ConfigError(f"caption index: no captions in {root}'s {split} split")
    captions = sorted(seen)
    embeddings = _unit(np.concatenate([_encode(text_encoder, captions[i:i + _BATCH])
                                       for i in range(0, len(captions), _BATCH)]))
    out = Path(out)
    np.savez_compressed(out, captions=np.array(captions, dtype=np.str_),
                        families=np.array([seen[c] for c in captions], dtype=np.str_),
                        embeddings=embeddings.astype(np.float16), text_encoder=np.array(text_encoder.name))
    return out


def _encode(text_encoder: Any, texts: Sequence[str]) -> np.ndarray:
    import torch

    with torch.no_grad():
        return text_encoder.encode(list(texts)).float().cpu().numpy()


def _unit(e: np.ndarray) -> np.ndarray:
    return e / np.maximum(np.linalg.norm(e, axis=1, keepdims=True), 1e-12)
