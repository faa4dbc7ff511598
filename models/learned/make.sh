#!/usr/bin/env bash
# How the shipped weights were made (docs/learned.md, "Training"): clean and DART
# demonstrations; behaviour cloning with openpi's image augmentation, 3 epochs; one DAgger
# round in which the cloned policy drives as it is deployed (replanning every 5 steps with
# temporal ensembling) and the recovering expert labels; one epoch of fine-tuning on all of it.
# Every step resumes if rerun. W is a scratch directory (about 2 GB of parquet).
# models/learned-noaug/make.sh is the recipe of the weights shipped in sessions 7-10.
set -euo pipefail
W=${W:-/work}
S=${SAFECAST:-safecast}
cd "$(dirname "$0")/../.."
# 1. Demonstrations: 571 of 600 clean episodes kept, 238 of 400 with DART noise.
$S demos --task all --inits 0..59 --image-size 128 --jobs 2 --out $W/demosE
$S demos --task all --inits 60..99 --image-size 128 --jobs 2 --dart-noise 0.1 --out $W/demosF
# 2. Behaviour cloning with openpi's augmentation, 3 epochs.
$S policy train models/learned/train.toml --demos $W/demosE --demos $W/demosF --out $W/model_bc
# 3. DAgger: the cloned policy drives (ensembled, as its metadata asks), the expert takes 30%
#    of the 5-step segments and labels every step.
$S demos --task all --inits 130..159 --image-size 128 --jobs 2 --dagger learned:$W/model_bc --dagger-beta 0.3 --out $W/demosH
# 4. One epoch of fine-tuning on clean + DART + DAgger data.
sed "/^\[train\]/a init_from = \"$W/model_bc\"" models/learned/finetune.toml > $W/finetune_d1.toml
$S policy train $W/finetune_d1.toml --demos $W/demosE --demos $W/demosF --demos $W/demosH --out $W/model_d1
# 5. Ship (SHIP=0 stops before this).
[ "${SHIP:-1}" = 0 ] && exit 0
cp $W/model_d1/model.safetensors $W/model_d1/card.json $W/model_d1/loss.png models/learned/
