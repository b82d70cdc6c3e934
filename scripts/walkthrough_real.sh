#!/usr/bin/env bash
# Walkthrough: a model of a real person from your own footage, and its action trajectories.
#
#   scripts/walkthrough_real.sh [--auto | --keyframes K.csv] [VIDEO [LANDMARKS [OUT_DIR]]]
#
# Defaults: VIDEO ../shared/data/person_c_take1.mp4, LANDMARKS ../shared/data/person_c_take1.landmarks68.csv
# (both beside this repository), OUT_DIR walkthrough_out.
#
# Where the landmarks come from (step 1):
#   (default)         LANDMARKS: a file of 68 iBUG landmarks per frame (CSV, OpenFace CSV, JSON, .pts folder);
#   --auto            `facemap landmarks` finds them with dlib (needs: .venv/bin/pip install '.[landmarks]');
#   --keyframes K.csv `facemap annotate` propagates the landmarks of a few hand-annotated keyframes (K.csv
#                     holds only their rows) to every frame.
# Set FACEMAP to choose the facemap command (default: .venv/bin/facemap, else facemap on the PATH).
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
DATA="$REPO/../shared/data"
MODE=given
KEYFRAMES=""
while [[ $# -gt 0 && "$1" == --* ]]; do
    case "$1" in
        --auto) MODE=auto; shift ;;
        --keyframes) MODE=keyframes; KEYFRAMES="${2:?--keyframes needs a file}"; shift 2 ;;
        --help|-h) sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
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
mkdir -p "$OUT"

step() { printf '\n== %s\n' "$*"; }
run() { printf '$ %s\n' "$*"; "$@"; }

# 1. Landmarks on every frame ------------------------------------------------------------------------
case "$MODE" in
    given)
        step "1. landmarks: given ($LANDMARKS)"
        [[ -e "$LANDMARKS" ]] || { echo "walkthrough_real.sh: no such landmarks file: $LANDMARKS" >&2; exit 2; }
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
if [[ -e "$OUT/labels.json" ]]; then
    step "2. action labels: keeping $OUT/labels.json (it exists and may hold your edits; delete it to propose again)"
else
    step "2. propose action labels (review $OUT/label_sheets/*.png and edit $OUT/labels.json if needed)"
    run "$FACEMAP" label "$VIDEO" --landmarks "$LANDMARKS" -o "$OUT/labels.json" --sheets "$OUT/label_sheets" \
        --measures "$OUT/measures.csv" --force
fi

# 3. The person's action-specific model (iBUG 68 has no forehead points: they are derived) -------------
step "3. build the action-specific model (forehead points derived from the brows and eyes)"
run "$FACEMAP" build --video "$VIDEO" --landmarks "$LANDMARKS" --labels "$OUT/labels.json" --scheme ibug68 \
    --every 2 -o "$OUT/model.npz" --force

# 4. Its report: orthogonality (Table 2), isolation (Fig. 10), modes (Figs. 3 and 6) --------------------
step "4. the model's report"
run "$FACEMAP" report "$OUT/model.npz" --video "$VIDEO" --landmarks "$LANDMARKS" --labels "$OUT/labels.json" \
    -o "$OUT/report" --force

# 5. Fit the model to the video with no landmarks: action trajectories ---------------------------------
step "5. fit the model to the video (no landmarks used): action trajectories"
run "$FACEMAP" fit "$OUT/model.npz" "$VIDEO" -o "$OUT/trajectories.csv" --landmarks-out "$OUT/fitted_landmarks.csv" \
    --force

# 6. Plot the fitted trajectories (Fig. 7) -------------------------------------------------------------
step "6. plot the fitted trajectories"
run "$FACEMAP" report "$OUT/model.npz" --video "$VIDEO" --landmarks "$LANDMARKS" --labels "$OUT/labels.json" \
    --trajectories "$OUT/trajectories.csv" -o "$OUT/report_fit" --force

step "done: $OUT/trajectories.csv (frame, time_s, the 10 actions, quality, lost), $OUT/report_fit/trajectories.png"
