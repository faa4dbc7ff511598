#!/usr/bin/env bash
# The DAgger weights of sessions 4-6 (d1, d2, d3; docs/learned.md, "The weights, session by
# session"); learned-noaug is make.sh's behaviour cloning alone. Clean and DART
# demonstrations, behaviour cloning, then two DAgger rounds with the scripted expert as the
# labeller, then a third round of two epochs (the learner replanning every step, as it did
# before it asked for temporal ensembling). Every step resumes if rerun. W is a scratch directory (about 6 GB of parquet).
set -euo pipefail
W=${W:-/work}
S=${SAFECAST:-safecast}
cd "$(dirname "$0")/../.."
# 1–2. make.sh's demonstrations and behaviour cloning, into $W/model_bc (not shipped).
SHIP=0 W=$W SAFECAST=$S bash models/learned-noaug/make.sh
# 3. DAgger round 1: the cloned policy drives (the expert takes 30% of the steps) and the
#    expert labels; fine-tune on everything so far.
$S demos --task all --inits 130..159 --image-size 128 --jobs 2 --dagger learned:$W/model_bc --dagger-beta 0.3 --replan 1 --ensemble off --out $W/demosH
finetune() { # $1 = previous weights, $2 = out, then the datasets
  local prev=$1 out=$2; shift 2
  { cat models/learned-noaug/finetune.toml; echo "init_from = \"$prev\""; } > $W/finetune_$(basename $out).toml
  $S policy train $W/finetune_$(basename $out).toml "$@" --out $out
}
finetune $W/model_bc $W/model_d1 --demos $W/demosE --demos $W/demosF --demos $W/demosH
# 4. DAgger round 2, from round 1's weights.
$S demos --task all --inits 160..189 --image-size 128 --jobs 2 --dagger learned:$W/model_d1 --dagger-beta 0.3 --replan 1 --ensemble off --out $W/demosI
finetune $W/model_d1 $W/model_d2 --demos $W/demosE --demos $W/demosH --demos $W/demosI
# 5. DAgger round 3, from round 2's weights: two epochs on the clean set and this round's
#    episodes, with the auxiliary (object position) loss weighted 1.0.
$S demos --task all --inits 190..219 --image-size 128 --jobs 2 --dagger learned:$W/model_d2 --dagger-beta 0.3 --replan 1 --ensemble off --out $W/demosJ
{ sed 's/^epochs = 1/epochs = 2/; s/^aux_weight = 0.5/aux_weight = 1.0/' models/learned-noaug/finetune.toml
  echo "init_from = \"$W/model_d2\""; } > $W/finetune_model_d3.toml
$S policy train $W/finetune_model_d3.toml --demos $W/demosE --demos $W/demosJ --out $W/model_d3
# d3 (shipped in session 6) is $W/model_d3; make.sh makes the weights shipped now.
