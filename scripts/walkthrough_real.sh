#!/usr/bin/env bash
# Walkthrough: a model of a real person from your own footage, its action trajectories, and a Blender head.
#
#   scripts/walkthrough_real.sh [--auto | --keyframes K.csv] [--from STEP] [--new NEW_VIDEO] [VIDEO [LANDMARKS [OUT_DIR]]]
#
# Defaults: VIDEO ../shared/data/person_c_take1.mp4, LANDMARKS ../shared/data/person_c_take1.landmarks68.csv
# (both beside this repository), OUT_DIR walkthrough_out.
#
# Where the landmarks come from (step 1):
#   (default)         LANDMARKS: a file of 68 iBUG landmarks per frame (CSV, OpenFace CSV, JSON, .pts folder);
#   --auto            `facemap landmarks` finds them with dlib (needs: .venv/bin/pip install '.[landmarks]');
#   --keyframes K.csv `facemap annotate` propagates the landmarks of a few hand-annotated keyframes (K.csv
#                     holds only their rows) to every frame.
# The steps, in order (--from STEP starts at STEP, reusing the earlier steps' outputs in OUT_DIR):
#   landmarks, labels, build, report, fit, plot, blender (bake onto an ARKit-named head, render a few
#   frames), export (.blend, .glb, .fbx, weights CSV). E.g. edit OUT_DIR/labels.json, then --from build.
#   An existing OUT_DIR/labels.json is never overwritten (delete it to have labels proposed again).
# --new NEW_VIDEO: steps fit to export track and bake a new clip of the same person (no landmarks needed), as a
#   user does once the model is built; facemap fit warns if the clip shows what the training take lacked.
# Set FACEMAP to choose the facemap command (default: .venv/bin/facemap, else facemap on the PATH).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DATA="$(cd "$REPO/.." && pwd)/shared/data"
MODE=given
KEYFRAMES=""
NEW=""
STEPS=(landmarks labels build report fit plot blender export)
FROM=landmarks
while [[ $# -gt 0 && "$1" == --* ]]; do
    case "$1" in
        --auto) MODE=auto; shift ;;
        --keyframes) MODE=keyframes; KEYFRAMES="${2:?--keyframes needs a file}"; shift 2 ;;
        --new) NEW="${2:?--new needs a video}"; shift 2 ;;
        --from) FROM="${2:?--from needs a step: ${STEPS[*]}}"; shift 2 ;;
        --help|-h) awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "$0"; exit 0 ;;
        *) echo "walkthrough_real.sh: unknown option $1 (try --help)" >&2; exit 2 ;;
    esac
done
VIDEO="${1:-$DATA/person_c_take1.mp4}"
LANDMARKS="${2:-$DATA/person_c_take1.landmarks68.csv}"
OUT="${3:-walkthrough_out}"
if [[ -z "${FACEMAP:-}" ]]; then
    if [[ -x "$REPO/.venv/bin/facemap" ]]; then FACEMAP="$REPO/.venv/bin/facemap"; else FACEMAP=facemap; fi
fi
[[ -f "$VIDEO" ]] || { echo "walkthrough_real.sh: no such video: $VIDEO" >&2; exit 2; }
[[ -z "$NEW" || -f "$NEW" ]] || { echo "walkthrough_real.sh: --new: no such video: $NEW" >&2; exit 2; }
FIT_VIDEO="${NEW:-$VIDEO}"
[[ " ${STEPS[*]} " == *" $FROM "* ]] || {
    echo "walkthrough_real.sh: --from $FROM: not a step (one of: ${STEPS[*]})" >&2; exit 2; }
mkdir -p "$OUT"

step() { printf '\n== %s\n' "$*"; }
run() { printf '$ %s\n' "$*"; "$@"; }
# todo STEP: true if STEP is run (it is --from's step or a later one).
todo() {
    local s
    for s in "${STEPS[@]}"; do
        [[ "$s" == "$FROM" ]] && return 0
        [[ "$s" == "$1" ]] && return 1
    done
    return 1
}
# need FILE STEP: FILE (made by STEP) must exist when STEP is skipped with --from.
need() {
    [[ -e "$1" ]] || { echo "walkthrough_real.sh: --from $FROM: $1 is missing (made by step '$2': start there)" >&2
                       exit 2; }
}

# 1. Landmarks on every frame ------------------------------------------------------------------------
if [[ "$MODE" != given ]] && ! todo landmarks; then MODE=reuse; fi  # --from a later step
case "$MODE" in
    given)
        step "1. landmarks: given ($LANDMARKS)"
        [[ -e "$LANDMARKS" ]] || { echo "walkthrough_real.sh: no such landmarks file: $LANDMARKS" >&2; exit 2; }
        ;;
    reuse)
        LANDMARKS="$OUT/landmarks.csv"
        step "1. landmarks: reusing $LANDMARKS"
        need "$LANDMARKS" landmarks
        ;;
    auto)
        step "1. landmarks: automatic (dlib, 68 iBUG points; research-use model)"
        LANDMARKS="$OUT/landmarks.csv"
        run "$FACEMAP" landmarks "$VIDEO" -o "$LANDMARKS" --force
        ;;
    keyframes)
        step "1. landmarks: propagated from the keyframes in $KEYFRAMES"
        LANDMARKS="$OUT/landmarks.csv"
        # --omit-lost: frames where the face was lost are left out, since facemap build needs landmarks on
        # every frame it is given. Look at $OUT/annotate_review/review.png, add the worst frames to the
        # keyframes and run again if they are wrong.
        run "$FACEMAP" annotate "$VIDEO" --keyframes "$KEYFRAMES" -o "$LANDMARKS" --scheme ibug68 --rounds 2 \
            --omit-lost --report "$OUT/annotate_review" --force
        ;;
esac

# 2. Action labels, proposed from the landmarks' geometry, for review ---------------------------------
# Never --force here: labels.json may hold your corrections. Delete it to have labels proposed again.
if ! todo labels; then
    step "2. action labels: using $OUT/labels.json"
    need "$OUT/labels.json" labels
elif [[ -e "$OUT/labels.json" ]]; then
    step "2. action labels: keeping $OUT/labels.json (it exists and may hold your edits; delete it to propose again)"
else
    step "2. propose action labels (review $OUT/label_sheets/*.png and edit $OUT/labels.json if needed)"
    run "$FACEMAP" label "$VIDEO" --landmarks "$LANDMARKS" -o "$OUT/labels.json" --sheets "$OUT/label_sheets" \
        --measures "$OUT/measures.csv" --force
fi

# 3. The person's action-specific model (iBUG 68 has no forehead points: they are derived) -------------
if todo build; then
    step "3. build the action-specific model (forehead points derived from the brows and eyes)"
    run "$FACEMAP" build --video "$VIDEO" --landmarks "$LANDMARKS" --labels "$OUT/labels.json" --scheme ibug68 \
        --every 2 -o "$OUT/model.npz" --force
else
    need "$OUT/model.npz" build
fi

# 4. Its report: orthogonality (Table 2), isolation (Fig. 10), modes (Figs. 3 and 6) --------------------
if todo report; then
    step "4. the model's report"
    run "$FACEMAP" report "$OUT/model.npz" --video "$VIDEO" --landmarks "$LANDMARKS" --labels "$OUT/labels.json" \
        -o "$OUT/report" --force
fi

# 5. Fit the model to the video with no landmarks: action trajectories ---------------------------------
if todo fit; then
    if [[ -n "$NEW" ]]; then step "5. fit the model to a new clip of the person, $NEW (no landmarks used)"
    else step "5. fit the model to the video (no landmarks used): action trajectories"; fi
    run "$FACEMAP" fit "$OUT/model.npz" "$FIT_VIDEO" -o "$OUT/trajectories.csv" \
        --landmarks-out "$OUT/fitted_landmarks.csv" --force
else
    need "$OUT/trajectories.csv" fit
fi

# 6. Plot the fitted trajectories (Fig. 7) -------------------------------------------------------------
if todo plot; then
    step "6. plot the fitted trajectories"
    run "$FACEMAP" report "$OUT/model.npz" --video "$VIDEO" --landmarks "$LANDMARKS" --labels "$OUT/labels.json" \
        --trajectories "$OUT/trajectories.csv" -o "$OUT/report_fit" --force
fi

# 7. Bake the take onto an ARKit-named head in Blender (shape keys matched by name), render a few frames -----
# A fresh scene takes the take's frame rate, so scene frame 1 + f is take frame f; lost frames (NaN rows)
# follow --lost (auto: short gaps interpolate, longer ones hold). A handful of renders: ~0.3 s each at 256².
N_FRAMES=1  # (a dry run, FACEMAP=echo, writes no trajectories)
if [[ -f "$OUT/trajectories.csv" ]]; then N_FRAMES=$(( $(wc -l < "$OUT/trajectories.csv") - 1 )); fi
RENDER_FRAMES="1:$N_FRAMES:$(( N_FRAMES / 8 > 1 ? N_FRAMES / 8 : 1 ))"
if todo blender; then
    step "7. bake onto an ARKit-named head in Blender; render scene frames $RENDER_FRAMES headless (Workbench)"
    run "$FACEMAP" keyframe "$OUT/trajectories.csv" --head dense-arkit -o "$OUT/take.blend" \
        --render "$OUT/head_frames" --frames "$RENDER_FRAMES" --lost auto --force
fi

# 8. Export for other tools: .blend, .glb (glTF morph-target animation), .fbx and the shape-key weights CSV --
step "8. export the take: .blend, .glb, .fbx and a weights CSV"
run "$FACEMAP" export "$OUT/trajectories.csv" -o "$OUT/exports" --head dense-arkit --lost auto --force

TAKE="$(basename "$OUT/trajectories.csv" .csv)"
step "done: the outputs, in $OUT"
printf '  %-13s %s\n' \
    landmarks "$LANDMARKS" \
    labels "$OUT/labels.json (proposals: review $OUT/label_sheets/*.png; measures $OUT/measures.csv)" \
    model "$OUT/model.npz (report: $OUT/report/)" \
    trajectories "$OUT/trajectories.csv (of $(basename "$FIT_VIDEO"): frame, time_s, the model's actions, quality, lost, head pose)" \
    fitted "$OUT/fitted_landmarks.csv" \
    plot "$OUT/report_fit/trajectories.png" \
    blender "$OUT/take.blend (action FaceMap_trajectories on FaceMapHead's ARKit shape keys)" \
    renders "$OUT/head_frames/frame_*.png (scene frames $RENDER_FRAMES; render.json)" \
    exports "$OUT/exports/$TAKE.blend, $TAKE.glb, $TAKE.fbx, ${TAKE}_weights.csv"
printf '\nEdited %s? Build again from it (and redo the later steps):\n  %s --from build %q %q %q\n' \
    "$OUT/labels.json" "$0" "$VIDEO" "$LANDMARKS" "$OUT"
