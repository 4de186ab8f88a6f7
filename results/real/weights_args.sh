# Sourced by the results/real/*.sh scripts: their arguments name the models to run, one table
# row set each. An argument is `shipped` (the shipped model and localiser), WEIGHTS.safetensors,
# or WEIGHTS.safetensors,LOCALISER.safetensors (a fine model with its own localiser); any of them
# with `+nofit` appended runs `reconstruct --no-fit` (the decoder's own mesh, not fitted to the
# U-Net's probabilities as reconstruct's mesh is by default). Sets:
#   given[i]       the argument as written (the row's name);
#   model_args[i]  the reconstruct options for it ("" for the shipped model), paths made
#                  absolute so that they survive the scripts' cd to the repository root.
# No arguments: one row, the shipped model.
given=(); model_args=()
for w in "${@:-shipped}"; do
  given+=("$w")
  fit=""
  if [[ "$w" == *+nofit ]]; then fit=" --no-fit"; w="${w%+nofit}"; fi
  if [ "$w" = shipped ]; then model_args+=("${fit# }"); continue; fi
  a="--weights $(realpath -m -- "${w%%,*}")"
  [[ "$w" != *,* ]] || a+=" --localiser $(realpath -m -- "${w#*,}")"
  model_args+=("$a$fit")
done
