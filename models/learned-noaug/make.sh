#!/usr/bin/env bash
# How the weights of `--policy learned-noaug` (shipped as `learned` in sessions 7-10) were made (docs/learned.md, "Training"): clean and DART
# demonstrations, then behaviour cloning, 3 epochs. Played with temporal ensembling (the
# policy's metadata asks for it) these weights succeed in 405 of 500 source episodes; the
# DAgger rounds of make_dagger.sh reach 446 but take over 90 minutes of training in all.
# Every step resumes if rerun. W is a scratch directory (about 1.5 GB of parquet).
set -euo pipefail
W=${W:-/work}
S=${SAFECAST:-safecast}
cd "$(dirname "$0")/../.."
# 1. Demonstrations: 571 of 600 clean episodes kept, 238 of 400 with DART noise (344 s, 435 s).
$S demos --task all --inits 0..59 --image-size 128 --jobs 2 --out $W/demosE
$S demos --task all --inits 60..99 --image-size 128 --jobs 2 --dart-noise 0.1 --out $W/demosF
# 2. Behaviour cloning, 3 epochs (1,642 s in session 7).
$S policy train models/learned-noaug/train.toml --demos $W/demosE --demos $W/demosF --out $W/model_bc
# 3. Ship (SHIP=0 stops before this; make_dagger.sh starts from $W/model_bc).
[ "${SHIP:-1}" = 0 ] && exit 0
cp $W/model_bc/model.safetensors $W/model_bc/card.json $W/model_bc/loss.png models/learned-noaug/
