"""Mirror images of a dataset's clips: HumanML3D's left/right augmentation, carried through to the physics.

HumanML3D doubles its data with mirrored copies (ids prefixed ``M``): every joint's x negated (+X is the body's
left), left and right joints swapped, "left" and "right" swapped in the captions. For simulator-augmented data the
environment is reflected too: wind along +X (w_x) becomes wind along -X; w_y (along +Z) and gravity are unchanged.
The humanoid is left/right symmetric by construction (``simdiff.physics.humanoid`` averages each pair of bones), so
the mirror of a tracked rollout under (g, w_x, w_y) is a tracked rollout of the mirrored reference under
(g, -w_x, w_y) (with mirrored planner noise): a physically valid sample, not an approximation.

Why it matters for the adapters: physics is symmetric under the reflection, but a few hundred rollouts are not,
and a model trained on them can learn a response to w_x that is not odd in it; with every clip present in both
images, the data's mean response to a lateral wind is odd in w_x by construction.

The features are mirrored channel by channel (:func:`simdiff.motion.mirror_features`), which is exact and keeps
every frame; re-encoding mirrored joints, as the HumanML3D scripts do with raw mocap, would retarget them to its
left/right-asymmetric template, turn the clip's heading a little and so move a walk's root sideways by up to 31 cm
over 9 s (measured on the library): the very drift the wind condition is about.
"""
from __future__ import annotations

import logging
import re
import shutil
from pathlib import Path
from typing import Any

from simdiff.data import folder
from simdiff.errors import DatasetError

log = logging.getLogger(__name__)

#: Prefix of a mirrored clip's id, as in HumanML3D (M000001 is the mirror of 000001).
MIRROR_PREFIX = "M"
#: What the mirror wrote, from which source, inside the output folder.
MIRROR_RECORD = "mirror.json"
#: Words that name a side or a turning sense, and their mirror images (lower case; case is kept when swapped).
_SWAPS: dict[str, str] = {
    "left": "right", "right": "left",
    "leftward": "rightward", "rightward": "leftward", "leftwards": "rightwards", "rightwards": "leftwards",
    "clockwise": "counterclockwise", "counterclockwise": "clockwise", "anticlockwise": "clockwise",
    "counter-clockwise": "clockwise", "anti-clockwise": "clockwise",
}
_WORD = re.compile(r"[A-Za-z]+(?:-[A-Za-z]+)?")


def mirror_wind(wind: tuple[float, float]) -> tuple[float, float]:
    """Wind (w_x along +X, w_y along +Z) in the mirror image: the lateral component changes sign."""
    return (-float(wind[0]) + 0.0, float(wind[1]))  # + 0.0: no -0.0 in the written files


def _swap_word(word: str) -> str:
    swapped = _SWAPS.get(word.lower())
    if swapped is None:  # "left-hand", "left-handed": swap the parts of a compound not listed whole
        return "-".join(_swap_word(part) for part in word.split("-")) if "-" in word else word
    if word.isupper():
        return swapped.upper()
    return swapped.capitalize() if word[:1].isupper() else swapped


def mirror_text(text: str) -> str:
    """A caption with its sides and turning senses swapped ("turns left" -> "turns right")."""
    return _WORD.sub(lambda m: _swap_word(m.group(0)), text)


def mirror_caption(caption: folder.Caption) -> folder.Caption:
    """The caption of the mirrored clip: text and ``word/POS`` tokens swapped alike, the same span."""
    tokens = []
    for token in caption.tokens:
        word, sep, tag = token.partition("/")
        tokens.append(_swap_word(word) + sep + tag)
    return folder.Caption(mirror_text(caption.text), tuple(tokens), caption.start, caption.end)


def mirror_clip(src: Path, out: Path, clip_id: str) -> str:
    """Write the mirror of ``src``'s clip ``clip_id`` into ``out``'s per-clip folders; returns the new id."""
    from simdiff.motion import features_to_joints, mirror_features

    new_id = MIRROR_PREFIX + clip_id
    feats = mirror_features(folder.load_features(src / folder.FEATURES_DIR / f"{clip_id}.npy"))
    stored = features_to_joints(feats)  # = the mirror of the source's stored joints, exactly
    folder.write_npy(out / folder.JOINTS_DIR / f"{new_id}.npy", stored)
    folder.write_npy(out / folder.FEATURES_DIR / f"{new_id}.npy", feats)
    captions = folder.read_captions(src / folder.TEXTS_DIR / f"{clip_id}.txt")
    folder.write_captions(out / folder.TEXTS_DIR / f"{new_id}.txt", [mirror_caption(c) for c in captions])
    meta_path = src / folder.META_DIR / f"{clip_id}.json"
    if meta_path.is_file():
        folder.write_json(out / folder.META_DIR / f"{new_id}.json",
                          {**folder.read_json(meta_path), "mirrored_from": clip_id})
    phi_path = src / folder.PHI_DIR / f"{clip_id}.json"
    if phi_path.is_file():
        folder.read_phi(phi_path)  # checked; the values are taken as written (read_phi rounds to float32)
        data = folder.read_json(phi_path)
        folder.write_json(out / folder.PHI_DIR / f"{new_id}.json",
                          {**data, "wind": list(mirror_wind(data["wind"])), "mirrored_from": clip_id})
    return new_id


def mirror_dataset(src: str | Path, out: str | Path) -> dict[str, Any]:
    """Write ``out``: the mirror image of every clip listed in ``src``'s splits (ids ``M<id>``, the same split),
    with ``src``'s Mean/Std. Merge it with ``src`` (``simdiff-dataset merge``) to train on both images.

    Built beside ``out`` and renamed into place at the end, so a failed run leaves nothing half-written under it.
    """
    src, out = Path(src), Path(out)
    if not src.is_dir():
        raise DatasetError(f"src: dataset folder {src} does not exist")
    folder.check_new_folder(out, "mirror")
    folder.load_stats_files(src)  # checked before any work
    splits = {split: folder.read_split(src, split) for split in folder.SPLITS}
    listed = {i for ids in splits.values() for i in ids}
    already = sorted(i for i in listed if i.startswith(MIRROR_PREFIX) and i[len(MIRROR_PREFIX):] in listed)
    if already:
        raise DatasetError(f"{src}: already holds mirror images ({already[0]!r} beside its source); "
                           f"mirroring it again would write clips that exist")
    with folder.built_beside(out, "mirror", ".mirroring") as tmp:
        written: dict[str, list[str]] = {}
        skipped: dict[str, str] = {}
        for split, ids in splits.items():
            written[split] = []
            for clip_id in ids:
                try:
                    written[split].append(mirror_clip(src, tmp, clip_id))
                except DatasetError as exc:  # as the training loader and augment do: skip it, say which and why
                    log.warning("mirror: skipped %s: %s", clip_id, exc)
                    skipped[clip_id] = str(exc)
            written[split].sort()
            folder.write_split(tmp, split, written[split])
        for name in ("Mean.npy", "Std.npy"):
            shutil.copyfile(src / name, tmp / name)
        record = {"source": str(src), "clips": {k: len(v) for k, v in written.items()},
                  "prefix": MIRROR_PREFIX, "wind": "w_x negated, w_y and gravity kept", "skipped": skipped}
        folder.write_json(tmp / MIRROR_RECORD, record)
    return record
