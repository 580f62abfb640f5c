"""The T2M text-motion evaluator of Guo et al. (2022), layer for layer, so the official ``finest.tar`` loads.

Three encoders (FACTS.md section 6), with the official module and parameter names:

- ``movement_encoder`` (MovementConvEncoder): features without foot contacts (259) ->
  Conv1d(k4,s2,p1)-Dropout(0.2)-LeakyReLU(0.2) twice -> Linear; a quarter as many frames out.
- ``motion_encoder`` (MotionEncoderBiGRUCo): Linear -> BiGRU over ``length // 4`` steps -> both last states ->
  Linear -> LayerNorm -> LeakyReLU(0.2) -> Linear.
- ``text_encoder`` (TextEncoderBiGRUCo): word vector + Linear(POS one-hot) -> Linear -> BiGRU -> both last
  states -> Linear -> LayerNorm -> LeakyReLU(0.2) -> Linear.

The widths are a frozen :class:`EvaluatorConfig`; its defaults are the official ones. A checkpoint's widths are
read from its tensor shapes, so the same loader takes the official weights and our smaller bundled ones, and a
``config.json`` beside a checkpoint that disagrees with its shapes is refused.
"""
from __future__ import annotations

import dataclasses
import json
import logging
from pathlib import Path
from typing import Any, Mapping

import torch
from torch import nn
from torch.nn.utils.rnn import pack_padded_sequence

from simdiff.errors import CheckpointError, MissingAssetError
from simdiff.motion_value import FEATURE_DIM
from simdiff.skeleton import MAX_FRAMES

log = logging.getLogger(__name__)

#: Foot-contact channels are the last four features; the evaluator never sees them.
FOOT_CONTACT_DIMS = 4
#: Keys of the three encoders in an official ``text_mot_match/model/finest.tar``.
CHECKPOINT_KEYS: tuple[str, ...] = ("movement_encoder", "text_encoder", "motion_encoder")


@dataclasses.dataclass(frozen=True)
class EvaluatorConfig:
    """Widths and protocol constants of the T2M evaluator; the defaults are the official HumanML3D ones."""

    dim_pose: int = FEATURE_DIM
    dim_word: int = 300
    dim_pos_ohot: int = 15
    dim_movement_enc_hidden: int = 512
    dim_movement_latent: int = 512
    dim_motion_hidden: int = 1024
    dim_text_hidden: int = 512
    dim_coemb_hidden: int = 512
    max_text_len: int = 20
    unit_length: int = 4
    max_motion_length: int = MAX_FRAMES

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "EvaluatorConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise CheckpointError(f"evaluator config: unknown field(s) {unknown}; expected a subset of {sorted(names)}")
        return cls(**{k: int(v) for k, v in data.items()})

    def to_dict(self) -> dict[str, int]:
        return dataclasses.asdict(self)


def _init_weight(module: nn.Module) -> None:
    # The official init_weight: Xavier-normal weights, zero biases, for conv and linear layers.
    if isinstance(module, (nn.Conv1d, nn.Linear, nn.ConvTranspose1d)):
        nn.init.xavier_normal_(module.weight)
        if module.bias is not None:
            nn.init.zeros_(module.bias)


class MovementConvEncoder(nn.Module):
    """(B, T, input_size) -> (B, T // 4, output_size): two stride-2 convolutions, then a per-step Linear."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__()
        self.main = nn.Sequential(
            nn.Conv1d(input_size, hidden_size, 4, 2, 1),
            nn.Dropout(0.2),
            nn.LeakyReLU(0.2),
            nn.Conv1d(hidden_size, output_size, 4, 2, 1),
            nn.Dropout(0.2),
            nn.LeakyReLU(0.2),
        )
        self.out_net = nn.Linear(output_size, output_size)
        self.apply(_init_weight)

    def forward(self, inputs: torch.Tensor) -> torch.Tensor:
        outputs = self.main(inputs.permute(0, 2, 1)).permute(0, 2, 1)  # convolve over time: (B, C, T)
        return self.out_net(outputs)


class _BiGRUCo(nn.Module):
    """Shared body of the two co-embedding encoders: Linear -> BiGRU -> [last fwd, last bwd] -> MLP head."""

    def __init__(self, input_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__()
        self.input_emb = nn.Linear(input_size, hidden_size)
        self.gru = nn.GRU(hidden_size, hidden_size, batch_first=True, bidirectional=True)
        self.output_net = nn.Sequential(
            nn.Linear(hidden_size * 2, hidden_size),
            nn.LayerNorm(hidden_size),
            nn.LeakyReLU(0.2),
            nn.Linear(hidden_size, output_size),
        )
        self.input_emb.apply(_init_weight)
        self.output_net.apply(_init_weight)
        # A learned initial state (official): one vector per direction, shared by the batch.
        self.hidden = nn.Parameter(torch.randn(2, 1, hidden_size))

    def _encode(self, inputs: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        embs = self.input_emb(inputs)
        hidden = self.hidden.repeat(1, inputs.shape[0], 1)
        # enforce_sorted=False: same result as the official sort-by-length, without asking callers to sort.
        packed = pack_padded_sequence(embs, lengths.cpu().long(), batch_first=True, enforce_sorted=False)
        _, last = self.gru(packed, hidden)  # last: (2, B, H), batch order restored by torch
        return self.output_net(torch.cat([last[0], last[1]], dim=-1))


class MotionEncoderBiGRUCo(_BiGRUCo):
    """(B, T/4, latent) movement codes and their lengths (in units of 4 frames) -> (B, coemb)."""

    def forward(self, inputs: torch.Tensor, m_lens: torch.Tensor) -> torch.Tensor:
        return self._encode(inputs, m_lens)


class TextEncoderBiGRUCo(_BiGRUCo):
    """Word vectors (B, L, word), POS one-hots (B, L, pos) and token counts -> (B, coemb)."""

    def __init__(self, word_size: int, pos_size: int, hidden_size: int, output_size: int) -> None:
        super().__init__(word_size, hidden_size, output_size)
        self.pos_emb = nn.Linear(pos_size, word_size)
        self.pos_emb.apply(_init_weight)

    def forward(self, word_embs: torch.Tensor, pos_onehot: torch.Tensor, cap_lens: torch.Tensor) -> torch.Tensor:
        return self._encode(word_embs + self.pos_emb(pos_onehot), cap_lens)


class T2MEncoders(nn.Module):
    """The three encoders under their checkpoint names, plus the two co-embedding entry points."""

    def __init__(self, config: EvaluatorConfig = EvaluatorConfig()) -> None:
        super().__init__()
        self.config = config
        self.movement_encoder = MovementConvEncoder(
            config.dim_pose - FOOT_CONTACT_DIMS, config.dim_movement_enc_hidden, config.dim_movement_latent
        )
        self.text_encoder = TextEncoderBiGRUCo(
            config.dim_word, config.dim_pos_ohot, config.dim_text_hidden, config.dim_coemb_hidden
        )
        self.motion_encoder = MotionEncoderBiGRUCo(
            config.dim_movement_latent, config.dim_motion_hidden, config.dim_coemb_hidden
        )

    def encode_motion(self, motions: torch.Tensor, lengths: torch.Tensor) -> torch.Tensor:
        """``motions`` (B, T, 263) normalised with the evaluator's stats, zero-padded; ``lengths`` in frames."""
        movements = self.movement_encoder(motions[..., : self.config.dim_pose - FOOT_CONTACT_DIMS])
        units = torch.clamp(lengths // self.config.unit_length, min=1)
        return self.motion_encoder(movements, units)

    def encode_text(self, word_embs: torch.Tensor, pos_onehot: torch.Tensor, cap_lens: torch.Tensor) -> torch.Tensor:
        return self.text_encoder(word_embs, pos_onehot, cap_lens)


# --------------------------------------------------------------------------------------------- checkpoints
def config_from_state(state: Mapping[str, Mapping[str, torch.Tensor]], **protocol: int) -> EvaluatorConfig:
    """Widths read off the tensors of a checkpoint (official layout); ``protocol`` sets max_text_len etc."""
    try:
        mov, txt, mot = (state[k] for k in CHECKPOINT_KEYS)
        conv = mov["main.0.weight"]  # (hidden, input, 4)
        return EvaluatorConfig(
            dim_pose=int(conv.shape[1]) + FOOT_CONTACT_DIMS,
            dim_movement_enc_hidden=int(conv.shape[0]),
            dim_movement_latent=int(mov["out_net.weight"].shape[0]),
            dim_word=int(txt["pos_emb.weight"].shape[0]),
            dim_pos_ohot=int(txt["pos_emb.weight"].shape[1]),
            dim_text_hidden=int(txt["input_emb.weight"].shape[0]),
            dim_motion_hidden=int(mot["input_emb.weight"].shape[0]),
            dim_coemb_hidden=int(mot["output_net.3.weight"].shape[0]),
            **protocol,
        )
    except (KeyError, AttributeError, IndexError, TypeError) as exc:
        raise CheckpointError(
            f"T2M checkpoint: expected the official layout (keys {list(CHECKPOINT_KEYS)} holding the encoders' "
            f"state dicts), missing or malformed entry: {exc}"
        ) from exc


def load_encoders(
    path: str | Path, config: EvaluatorConfig | None = None, map_location: str | torch.device = "cpu"
) -> T2MEncoders:
    """Load a ``finest.tar``-layout checkpoint (the official one or ours) into eval-mode encoders.

    The widths come from the tensors; ``config`` (or ``config.json`` beside the file) must agree with them and
    supplies the protocol constants (max_text_len, unit_length, max_motion_length).
    """
    path = Path(path)
    if not path.is_file():
        raise MissingAssetError(
            f"T2M evaluator checkpoint {path} not found (the official one is t2m/text_mot_match/model/finest.tar "
            f"from Guo et al.'s text-to-motion release; it cannot be downloaded here)"
        )
    try:
        checkpoint = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises several unrelated types for a corrupt or foreign file
        raise CheckpointError(f"{path}: not a readable torch checkpoint ({type(exc).__name__}: {exc})") from exc
    if not isinstance(checkpoint, Mapping):
        raise CheckpointError(f"{path}: expected a dict with keys {list(CHECKPOINT_KEYS)}, got {type(checkpoint)}")
    if config is None:
        config = _config_beside(path)
    protocol = {} if config is None else {
        k: getattr(config, k) for k in ("max_text_len", "unit_length", "max_motion_length")
    }
    found = config_from_state(checkpoint, **protocol)
    if config is not None and config != found:
        diff = {k: (v, getattr(found, k)) for k, v in config.to_dict().items() if getattr(found, k) != v}
        raise CheckpointError(f"{path}: config disagrees with the checkpoint's shapes (config, checkpoint): {diff}")
    model = T2MEncoders(found)
    for key in CHECKPOINT_KEYS:
        try:
            getattr(model, key).load_state_dict(checkpoint[key])
        except RuntimeError as exc:
            raise CheckpointError(f"{path}: {key} does not match the T2M architecture: {exc}") from exc
    log.info("loaded T2M evaluator %s (epoch %s)", path, checkpoint.get("epoch", "?"))
    return model.eval()


def _config_beside(path: Path) -> EvaluatorConfig | None:
    """The ``evaluator`` section of a ``config.json`` next to the checkpoint (ours), or None (the official)."""
    beside = path.with_name("config.json")
    if not beside.is_file():
        return None
    try:
        section = json.loads(beside.read_text(encoding="utf-8")).get("evaluator")
    except (OSError, ValueError, AttributeError) as exc:
        raise CheckpointError(f"{beside}: not a readable JSON object ({exc})") from exc
    return None if section is None else EvaluatorConfig.from_dict(section)


def save_encoders(model: T2MEncoders, path: str | Path, *, half: bool = False, **extra: Any) -> None:
    """Write the official ``finest.tar`` layout (three state dicts plus ``extra`` such as epoch and iter).

    ``half`` stores float16 tensors (half the bytes; load_state_dict casts them back to float32).
    """
    state: dict[str, Any] = dict(extra)
    for key in CHECKPOINT_KEYS:
        sub = getattr(model, key).state_dict()
        state[key] = {k: (v.half() if half and v.is_floating_point() else v.clone()) for k, v in sub.items()}
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    torch.save(state, tmp)
    tmp.replace(path)
