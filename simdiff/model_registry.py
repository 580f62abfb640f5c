"""Which models exist, by name: the bundled ``simdiff/assets/models/<name>/model.pt`` and the folders of an extra
models directory (``simdiff-watch --models DIR``). Torch-free (it only lists folders), so the watcher can refuse a
request naming an unknown model when it accepts it, long before any model loads.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Mapping

from simdiff.errors import ConfigError

#: Folder of the bundled checkpoints, one sub-folder per model.
MODELS_DIR = Path(__file__).resolve().parent / "assets" / "models"
#: The model ``model=None`` means.
DEFAULT_MODEL = "simdiff-small"
#: The default's binary-setting variant (categorical Sim Encoder, the same backbone): ``simdiff-eval`` of the
#: default puts its rows beside the default's in Table 1.
DEFAULT_CATEGORICAL = "simdiff-small-binary"
#: File name of the checkpoint inside a model folder (its config JSON is ``model.json``).
MODEL_FILE = "model.pt"


def available_models(models_dir: str | os.PathLike | None = None) -> dict[str, Path]:
    """Model names -> checkpoint files (``<models_dir>/<name>/model.pt``), sorted by name; None = the bundled."""
    root = Path(models_dir) if models_dir is not None else MODELS_DIR
    if not root.is_dir():
        return {}
    return {d.name: d / MODEL_FILE for d in sorted(root.iterdir()) if (d / MODEL_FILE).is_file()}


def offered_models(models_dir: str | os.PathLike | None = None) -> dict[str, Path]:
    """The bundled models, then those of ``models_dir`` (which wins a name clash), sorted by name."""
    offered = available_models()
    if models_dir is not None:
        offered.update(available_models(models_dir))
    return dict(sorted(offered.items()))


def unknown_model_message(name: str, offered: Mapping[str, Path]) -> str:
    """What a request naming a model that is not offered is told (the value and every name it could use)."""
    return f"unknown model {name!r}; available: {', '.join(sorted(offered)) or 'none'}"


def find_model(name: str, models_dir: str | os.PathLike | None = None) -> Path:
    """The checkpoint of the model called ``name`` (looked up by name, never used as a path), or a ConfigError
    naming the field, the value and the models offered."""
    offered = offered_models(models_dir)
    if name not in offered:
        where = "the bundled models" + (f" and {models_dir}" if models_dir is not None else "")
        raise ConfigError(f"request.model: {unknown_model_message(name, offered)} ({where})")
    return offered[name]


def earth_only(checkpoint: str | os.PathLike) -> bool:
    """Whether the model at ``checkpoint`` is a binary-setting one (categorical Sim Encoder: its one class is
    "tracked under Earth gravity in still air", so gravity and wind are not its inputs). Read from the config
    JSON beside the file, without torch; False when that file is missing or unreadable (loading will say why)."""
    try:
        side = json.loads((Path(checkpoint).parent / (Path(checkpoint).stem + ".json")).read_text(encoding="utf-8"))
        return (side["config"].get("adapters") or {}).get("sim_encoder") == "categorical"
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False
