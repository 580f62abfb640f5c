#!/usr/bin/env bash
# The bundled model `simdiff-small`, end to end, with the project's own commands. Resumable: rerun it after an
# interruption and it skips finished stages (RUN/<stage>.done) and continues unfinished ones from their last
# checkpoint (simdiff-train --resume; simdiff-dataset augment records every finished rollout).
#
#   bash examples/recipes/simdiff_small.sh                 # RUN=runs/simdiff-small, bundle into the package
#   RUN=/tmp/try BACKBONE_STEPS=200 ADAPTER_STEPS=100 AUG_LIMIT=20 bash examples/recipes/simdiff_small.sh  # smoke
#
# Stages and their time budget on the shared 2-core CPU machine this project is developed on (no GPU). Every
# training stage checkpoints every CHECKPOINT_MINUTES (5) minutes and stops at its step count or its MAX_MINUTES
# cap, whichever comes first. Step times: FACTS.md section 9 (unloaded) and measured here on 2026-12-14 at load
# average 8-9 (a smoke run of this script: CLIPS=60 BACKBONE_STEPS=20 ADAPTER_STEPS=10 AUG_LIMIT=6 AUG_CONDITIONS=1).
#   1. library     simdiff-dataset library (2,000 clips, 25 families)                     ~2 min (6 s for 60)
#   2. backbone    simdiff-train, MDM recipe, MiniLM text, d256/4 layers/ff512, 6 s      <= 240 min
#                  windows, batch 32, bf16 where the CPU has it natively (--precision auto; AMX or AVX512-BF16,
#                  else fp32, as emulated bf16 was 17x slower): ~0.5-1 s/step unloaded, 3.9 s/step under load, so the
#                  cap, not BACKBONE_STEPS, ends it on a busy machine
#   3. augment     simdiff-dataset augment --setting diverse (one parameter changed at a   ~300 min unloaded
#                  time) on train + val, AUG_CONDITIONS per clip, fast controller mode: 6.3 s per rollout per
#                  worker unloaded (bench dataset), 21 s measured under load; 1,700 clips x 3 = 5,100 rollouts
#   4. adapters    simdiff-train --mode adapters --init-from the backbone (frozen),       <= 120 min
#                  continuous Sim Encoder, batch 32 (0.48 s/step measured at batch 6 under load)
#   5. alpha       simdiff-eval --quick --split val, the paper's 12 alphas: Table 2 on   ~25 min under load
#                  the validation split
#   6. response    examples/recipes/probe_alpha.py: apex vs gravity, drift vs wind and   ~12 min
#                  input-check refusals per alpha (1 min per alpha at 3 seeds)
#   7. bundle      examples/recipes/bundle_model.py: default alpha chosen from 5 and 6,  < 1 min
#                  model card (configuration, data sizes, steps, wall times, loss curves) into DEST
#   8-10. binary   the binary-setting variant: Earth-only rollouts (BINARY_PER_FAMILY      ~18 + 22 min
#                  per family, fast mode: 251 rollouts in 18 min), categorical adapters (22 min cap), bundled into
#                  DEST-binary as an adapter-only file naming DEST/model.pt
# Then `simdiff-eval --out docs/eval/full --model simdiff-small` writes the full-size test-split report (59 min on 2 cores with two workers; docs/evaluation.md).
set -euo pipefail
cd "$(dirname "$0")/../.."

PY=${PY:-.venv/bin/python}
RUN=${RUN:-runs/simdiff-small}
DEST=${DEST:-simdiff/assets/models/simdiff-small}
CLIPS=${CLIPS:-2000}
THREADS=${THREADS:-1}                # 1 is steadiest on a shared 2-core machine
WORKERS=${WORKERS:-2}
CHECKPOINT_MINUTES=${CHECKPOINT_MINUTES:-5}
BACKBONE_STEPS=${BACKBONE_STEPS:-15000}
BACKBONE_MAX_MINUTES=${BACKBONE_MAX_MINUTES:-240}
AUG_CONDITIONS=${AUG_CONDITIONS:-3}
AUG_MODE=${AUG_MODE:-fast}
# The paper's d_L2 <= 7.0 is ambiguous about normalisation (FACTS.md section 3). On normalised features the
# filter keeps 8% of library rollouts (docs/library.md), too few to teach the adapters anything; on raw features
# a tracked walk scores ~2.2, so the filter then removes only bad tracking. Still `tracked` is required.
DL2_SPACE=${DL2_SPACE:-raw}
AUG_LIMIT=${AUG_LIMIT:-}
# Source selection for the augmentation (empty: every clip of the splits). The bundled model's card names the
# values it was made with (families where gravity and wind show, a few clips each, at most 6 s).
AUG_FAMILIES=${AUG_FAMILIES:-}       # e.g. jump_in_place,jump_forward,broad_jump,hop,skip,jumping_jacks,run,walk
AUG_PER_FAMILY=${AUG_PER_FAMILY:-}   # e.g. 8
AUG_MAX_SECONDS=${AUG_MAX_SECONDS:-}  # e.g. 6
AUG_SPLITS=${AUG_SPLITS:-train,val}
ADAPTER_STEPS=${ADAPTER_STEPS:-6000}
# MDM's velocity loss on the adapters: without it they learn errors that alternate from frame to frame (the body
# jumps up and down between frames: 24.9% of frames against the backbone's 4.8%; with weight 1, 8.9%; card).
VELOCITY_LOSS=${VELOCITY_LOSS:-1.0}
PROBE_SEEDS=${PROBE_SEEDS:-3}        # samples per setting in the per-alpha environment-response probe
ADAPTER_MAX_MINUTES=${ADAPTER_MAX_MINUTES:-120}
BINARY_PER_FAMILY=${BINARY_PER_FAMILY:-16}  # Earth rollouts per family for the binary variant (<= 6 s each)
BINARY_MAX_MINUTES=${BINARY_MAX_MINUTES:-22}
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}  # spin-waiting is 5-20x slower under contention

mkdir -p "$RUN"
LOG="$RUN/stages.log"   # "<stage> <start epoch> <end epoch>" per finished stage: the card's wall times

stage() {  # stage NAME COMMAND...: run once; a rerun after success is skipped
  local name=$1; shift
  if [[ -f "$RUN/$name.done" ]]; then echo "== $name: done earlier, skipped"; return; fi
  echo "== $name: $*"
  local start; start=$(date +%s)
  "$@"
  echo "$name $start $(date +%s)" >> "$LOG"
  touch "$RUN/$name.done"
}

stage library "$PY" -m simdiff.cli.dataset library --out "$RUN/library" --clips "$CLIPS"

stage backbone "$PY" -m simdiff.cli.train --data "$RUN/library" --out "$RUN/backbone" --resume \
  --latent-dim 256 --layers 4 --ff-size 512 --heads 4 --text-encoder all-minilm-l6-v2 \
  --batch-size 32 --pad-to batch --max-frames 120 --min-frames 24 --lr 2e-4 --ema 0.999 \
  --steps "$BACKBONE_STEPS" --max-minutes "$BACKBONE_MAX_MINUTES" --checkpoint-minutes "$CHECKPOINT_MINUTES" \
  --precision auto --threads "$THREADS" --meta '{"recipe": "examples/recipes/simdiff_small.sh", "stage": "backbone"}'

aug_args=(--setting diverse --conditions "$AUG_CONDITIONS" --mode "$AUG_MODE" --dl2-space "$DL2_SPACE"
          --workers "$WORKERS")
IFS=, read -ra splits <<< "$AUG_SPLITS"
for split in "${splits[@]}"; do aug_args+=(--split "$split"); done
[[ -n "$AUG_LIMIT" ]] && aug_args+=(--limit "$AUG_LIMIT")
[[ -n "$AUG_FAMILIES" ]] && aug_args+=(--families "$AUG_FAMILIES")
[[ -n "$AUG_PER_FAMILY" ]] && aug_args+=(--per-family "$AUG_PER_FAMILY")
[[ -n "$AUG_MAX_SECONDS" ]] && aug_args+=(--max-seconds "$AUG_MAX_SECONDS")
stage augment "$PY" -m simdiff.cli.dataset augment "$RUN/library" --out "$RUN/diverse" "${aug_args[@]}"

stage adapters "$PY" -m simdiff.cli.train --mode adapters --data "$RUN/diverse" --out "$RUN/adapters" --resume \
  --init-from "$RUN/backbone/model.pt" --sim-encoder continuous --placement after --default-alpha 1.0 \
  --velocity-loss "$VELOCITY_LOSS" --batch-size 32 --pad-to batch --max-frames 120 --min-frames 24 --lr 1e-4 \
  --steps "$ADAPTER_STEPS" --max-minutes "$ADAPTER_MAX_MINUTES" --checkpoint-minutes "$CHECKPOINT_MINUTES" \
  --precision auto --threads "$THREADS" --meta '{"recipe": "examples/recipes/simdiff_small.sh", "stage": "adapters"}'

stage alpha "$PY" -m simdiff.cli.eval --quick --split val --model "$RUN/adapters/model.pt" --data "$RUN/library" \
  --alphas 0.01,0.05,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0 --out "$RUN/alpha_val" --threads "$THREADS"

stage response "$PY" examples/recipes/probe_alpha.py "$RUN/adapters/model.pt" \
  --alphas 0.01,0.05,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9,1.0 --seeds "$PROBE_SEEDS" --out "$RUN/alpha_val/response.json"

stage bundle "$PY" examples/recipes/bundle_model.py --run "$RUN" --dest "$DEST"

# The binary-setting variant (the paper's Table 1 model): Earth / still-air rollouts only, a categorical Sim
# Encoder on the same frozen backbone, bundled as an adapter-only file beside the default (~4 MB).
stage binary_augment "$PY" -m simdiff.cli.dataset augment "$RUN/library" --out "$RUN/binary" --setting binary \
  --mode "$AUG_MODE" --dl2-space "$DL2_SPACE" --workers "$WORKERS" --split train \
  --per-family "$BINARY_PER_FAMILY" --max-seconds 6

stage binary_adapters "$PY" -m simdiff.cli.train --mode adapters --data "$RUN/binary" --out "$RUN/binary_adapters" \
  --resume --init-from "$DEST/model.pt" --sim-encoder categorical --placement after --default-alpha 1.0 \
  --batch-size 16 --pad-to batch --max-frames 120 --min-frames 24 --lr 2e-4 \
  --steps "$ADAPTER_STEPS" --max-minutes "$BINARY_MAX_MINUTES" --checkpoint-minutes "$CHECKPOINT_MINUTES" \
  --precision auto --threads "$THREADS" --meta '{"recipe": "examples/recipes/simdiff_small.sh", "stage": "binary_adapters"}'

stage binary_bundle "$PY" examples/recipes/bundle_model.py --run "$RUN" --dest "$DEST-binary" --binary-backbone "$DEST/model.pt"

echo "bundled into $DEST and $DEST-binary; next: simdiff-eval --model $DEST --out docs/eval/full"
