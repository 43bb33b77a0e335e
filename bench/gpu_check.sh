#!/usr/bin/env bash
# One GPU check, one JSON object on stdout (everything else goes to stderr), in under 8 minutes on
# one GPU:
#
#   model_speed_fp32 / model_speed_fp16   bench/model_speed.py --device cuda --json at 375x1242
#                                         (fp16 only where model_speed.py has --half; else the
#                                         fp16 entry says so)
#   stage_profile_fp32 / _fp16            bench/stage_profile.py --device cuda [--half], cfg1 and
#                                         cfg9 side by side at 375x1242
#   replay                                segtrack synth replay of a few val sequences at scale 1.0
#   train_cfg9                            bench/train_speed.py: steps/s and peak GPU memory of
#                                         cfg9 (configs/kitti_mots/table3_cfg9.yaml) at 375x1242
#                                         for 50 steps on the replay data
#   infer_fp32 / infer_fp16               infer.py --device cuda [--half] over the real video with
#                                         the freshly trained checkpoint: frames/s, tracks
#   export / exported                     segtrack export, then segtrack.deploy.run_exported on cuda
#   compare_fp16 / compare_exported       bench/gpu_report.py compare against infer_fp32: tracks
#                                         per class, identical txt lines, the tolerance used
#
# Every part runs under `timeout` within an overall budget (GPU_CHECK_BUDGET_S, default 450 s);
# a part that fails, times out or is skipped for lack of time is recorded as {"error": "..."}
# and the check goes on.
#
#   bash bench/gpu_check.sh > gpu_check.json
#
# Environment: PYTHON (default .venv/bin/python, else python3), SEGTRACK_SHARED_DATA (default
# ../shared/data), GPU_CHECK_DEVICE (default cuda), GPU_CHECK_BUDGET_S, GPU_CHECK_KEEP=1 keeps the
# work folder (its path is printed on stderr), GPU_CHECK_CHECKPOINT=CKPT tracks with that
# checkpoint instead of the 50-step one (a trained network gives a more telling fp16 comparison).
# GPU_CHECK_SMALL=1 runs every part at toy sizes (64x128 input, a tiny cfg9, 4 training steps, 8
# video frames): a smoke test of this script itself, e.g. with GPU_CHECK_DEVICE=cpu, where the
# fp16 parts end in errors (float16 autocast is CUDA only).
set -u

cd "$(dirname "$0")/.."
if [ -n "${PYTHON:-}" ]; then PY=$PYTHON
elif [ -x .venv/bin/python ]; then PY=.venv/bin/python
else PY=python3
fi
SHARED=${SEGTRACK_SHARED_DATA:-../shared/data}
DEVICE=${GPU_CHECK_DEVICE:-cuda}
BUDGET=${GPU_CHECK_BUDGET_S:-450}
VIDEO=$SHARED/videos/car-detection.mp4
WORK=$(mktemp -d "${TMPDIR:-/tmp}/gpu_check.XXXXXX")
PARTS=$WORK/parts
mkdir -p "$PARTS"
START=$SECONDS
echo "gpu_check: work folder $WORK" >&2
if [ "${GPU_CHECK_KEEP:-0}" != 1 ]; then trap 'rm -rf "$WORK"' EXIT; fi

# part NAME LIMIT_S CMD...: stdout -> parts/NAME.json, stderr -> parts/NAME.err, status -> .rc
part() {
    local name=$1 limit=$2
    shift 2
    local left=$((BUDGET - (SECONDS - START)))
    if [ "$left" -lt 15 ]; then
        echo "skipped: the ${BUDGET} s budget of gpu_check.sh was spent" > "$PARTS/$name.err"
        echo 125 > "$PARTS/$name.rc"
        echo "gpu_check: $name skipped (budget spent)" >&2
        return 125
    fi
    [ "$limit" -gt "$left" ] && limit=$left
    echo "gpu_check: $name (at most ${limit} s) ..." >&2
    local t0=$SECONDS
    timeout -k 10 "$limit" "$@" > "$PARTS/$name.json" 2> "$PARTS/$name.err"
    local rc=$?
    echo "$rc" > "$PARTS/$name.rc"
    echo "gpu_check: $name exit $rc after $((SECONDS - t0)) s" >&2
    return "$rc"
}

# fail NAME MESSAGE: a part that did not run (status 125: not run, MESSAGE says why)
fail() {
    echo "$2" > "$PARTS/$1.err"
    echo 125 > "$PARTS/$1.rc"
}

"$PY" - "$WORK/meta.json" "$DEVICE" "$BUDGET" <<'EOF'
import json, platform, sys
import torch
cuda = sys.argv[2].startswith("cuda") and torch.cuda.is_available()
meta = {
    "gpu_check": {
        "device": sys.argv[2],
        "gpu": torch.cuda.get_device_name(0) if cuda else None,
        "cuda_available": torch.cuda.is_available(),
        "torch": torch.__version__,
        "cuda": torch.version.cuda,
        "python": platform.python_version(),
        "budget_s": int(sys.argv[3]),
    }
}
open(sys.argv[1], "w").write(json.dumps(meta))
EOF

SIZE=(--height 375 --width 1242)
STEPS=50
SCALE=1.0
LAST=000039
NET=()
FRAMES=()
if [ "${GPU_CHECK_SMALL:-0}" = 1 ]; then
    SIZE=(--height 64 --width 128 --window 2 --reps 1)
    STEPS=4
    SCALE=0.25
    LAST=000009
    NET=(--model.init_args.network.backbone_depth 18 --model.init_args.network.base_width 8
         --model.init_args.network.norm group --model.init_args.network.temporal_hidden 8
         --model.init_args.network.mask_head_channels 8 --model.init_args.network.detections_per_img 5
         --model.init_args.network.anchor_sizes "[8, 16, 32, 64, 128]" --data.init_args.window 2
         --data.init_args.num_workers 0)
    FRAMES=(--max-frames 8)
fi

# 1. model speed, fp32 and (where supported) fp16
MS=(--configs cfg1 cfg9 "${SIZE[@]:0:4}")
[ "${GPU_CHECK_SMALL:-0}" = 1 ] && MS+=(--window 2 --reps 1 --no-export --e2e-height 64 --e2e-width 128 --e2e-window 2
                                        --e2e-rois 4 --e2e-detections 4)
part model_speed_fp32 120 "$PY" bench/model_speed.py --device "$DEVICE" "${MS[@]}" --json
if "$PY" bench/model_speed.py --help 2>/dev/null | grep -q -- '--half'; then
    part model_speed_fp16 120 "$PY" bench/model_speed.py --device "$DEVICE" "${MS[@]}" --half --json
else
    fail model_speed_fp16 "not measured: bench/model_speed.py has no --half option (fp32 only)"
fi

# 2. stage profile, cfg1 and cfg9 side by side
part stage_profile_fp32 90 "$PY" bench/stage_profile.py --device "$DEVICE" "${SIZE[@]}" --json
part stage_profile_fp16 90 "$PY" bench/stage_profile.py --device "$DEVICE" "${SIZE[@]}" --half --json

# 3. training: cfg9 at KITTI size (replay scale 1.0) for 50 steps
printf '0002 empty 000000 %s\n0006 empty 000000 %s\n' "$LAST" "$LAST" > "$WORK/gpu_check.seqmap"
part replay 90 "$PY" -m segtrack synth replay --annotations "$SHARED/kitti_mots" --seqmap "$WORK/gpu_check.seqmap" \
    --out "$WORK/replay" --scale "$SCALE" --seed 0
ACCEL=gpu
[ "${DEVICE%%:*}" = cuda ] || ACCEL=cpu
part train_cfg9 150 "$PY" bench/train_speed.py --out "$WORK/train_speed.json" --warmup-steps $((STEPS / 10)) -- fit \
    --config configs/kitti_mots/table3_cfg9.yaml \
    --data.init_args.root "$WORK/replay" \
    --data.init_args.train_seqmap seqmaps/fulltrain.seqmap --data.init_args.val_seqmap seqmaps/fulltrain.seqmap \
    --trainer.max_steps "$STEPS" --trainer.accelerator "$ACCEL" --trainer.devices 1 --trainer.logger false \
    --checkpoint_root "$WORK/ckpt" --run_name cfg9 --last_every_n_steps 0 ${NET[@]+"${NET[@]}"}
CKPT=${GPU_CHECK_CHECKPOINT:-$WORK/ckpt/cfg9/last.ckpt}

# 4. inference over the real video: fp32, fp16 autocast, and the exported TorchScript model.
# A 50-step network scores low: a tracker that takes every detection the network outputs (its
# box_score_thresh, 0.05, still applies) gives the comparison something to compare; the default
# thresholds (0.85 / 0.94) would leave no track at all.
cat > "$WORK/tracker.yaml" <<'EOF'
classes:
  car: {score_threshold: 0.0}
  pedestrian: {score_threshold: 0.0}
EOF
TRACKER=(--tracker "$WORK/tracker.yaml")
[ -n "${GPU_CHECK_CHECKPOINT:-}" ] && TRACKER=()
if [ -f "$CKPT" ]; then
    part infer_fp32 100 "$PY" infer.py --checkpoint "$CKPT" --source "$VIDEO" --out "$WORK/infer_fp32" \
        --device "$DEVICE" ${TRACKER[@]+"${TRACKER[@]}"} ${FRAMES[@]+"${FRAMES[@]}"} --quiet
    part infer_fp16 100 "$PY" infer.py --checkpoint "$CKPT" --source "$VIDEO" --out "$WORK/infer_fp16" \
        --device "$DEVICE" --half ${TRACKER[@]+"${TRACKER[@]}"} ${FRAMES[@]+"${FRAMES[@]}"} --quiet
    part export 90 "$PY" -m segtrack export --checkpoint "$CKPT" --out "$WORK/model.pt" --device "$DEVICE"
    if [ -f "$WORK/model.pt" ]; then
        part exported 100 "$PY" -m segtrack.deploy.run_exported --model "$WORK/model.pt" --source "$VIDEO" \
            --out "$WORK/exported" --device "$DEVICE" ${TRACKER[@]+"${TRACKER[@]}"} ${FRAMES[@]+"${FRAMES[@]}"} --quiet
    else
        fail exported "not run: segtrack export wrote no model"
    fi
else
    for name in infer_fp32 infer_fp16 export exported; do fail "$name" "not run: no checkpoint at $CKPT"; done
fi
# infer.py and the runner write summary.json into --out; their stdout is not JSON
for name in infer_fp32 infer_fp16 exported; do
    if [ -f "$WORK/$name/summary.json" ] && [ "$(cat "$PARTS/$name.rc")" = 0 ]; then
        cp "$WORK/$name/summary.json" "$PARTS/$name.json"
    fi
done
if [ -f "$PARTS/export.rc" ] && [ "$(cat "$PARTS/export.rc")" = 0 ]; then
    echo "{\"bytes\": $(stat -c %s "$WORK/model.pt")}" > "$PARTS/export.json"
fi
[ -f "$PARTS/train_cfg9.rc" ] && [ "$(cat "$PARTS/train_cfg9.rc")" = 0 ] && cp "$WORK/train_speed.json" "$PARTS/train_cfg9.json"
for pair in fp16:infer_fp16 exported:exported; do
    label=${pair%%:*} name=${pair#*:}
    if [ -f "$WORK/infer_fp32/summary.json" ] && [ -f "$WORK/$name/summary.json" ]; then
        part "compare_$label" 60 "$PY" bench/gpu_report.py compare "$WORK/infer_fp32" "$WORK/$name"
    else
        fail "compare_$label" "not compared: infer_fp32 or $name has no output"
    fi
done
if [ -f "$PARTS/replay.rc" ] && [ "$(cat "$PARTS/replay.rc")" = 0 ]; then
    echo "{\"sequences\": [\"0002\", \"0006\"], \"frames_each\": $((10#$LAST + 1)), \"scale\": $SCALE}" > "$PARTS/replay.json"
fi

"$PY" - "$WORK/meta.json" "$((SECONDS - START))" <<'EOF'
import json, sys
meta = json.load(open(sys.argv[1]))
meta["gpu_check"]["wall_s"] = int(sys.argv[2])
open(sys.argv[1], "w").write(json.dumps(meta))
EOF
"$PY" bench/gpu_report.py assemble "$WORK"
