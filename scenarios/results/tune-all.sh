#!/usr/bin/env bash
# The three tunes behind the tuned rows of docs/results.md (issue 15 item 3): differential
# evolution over ten genes per task, with the spec's selection step, sized for a night on 2 cores.
#
# Per task: a population of 20 (popsize 2 x 10 genes) over 11 generations on 3 tuning seeds of
# 600 s (660 runs), the 5 best distinct candidates and the defaults re-scored on 10 selection
# seeds (60 runs), and the kept parameters against the defaults on 10 held-out seeds (20 runs):
# about 740 runs, 80 min on 2 cores at about 13 core-s a run, so about 4 h for the three.
# A tune ships its parameters only if they beat the defaults on the held-out seeds; otherwise
# its fragment holds the defaults and says so (then the table has no tuned row for that task).
#
# Resumable: run it again after an interruption and every finished evaluation is read from
# out/tune-<task>/memo instead of being run again. The kept scores are keyed by the code, so run
# it in a checkout that does not change until it has finished (a git worktree, for example).
#
# Then copy each fragment's "set = [...]" line into the "tuned" variant of
# scenarios/results/main.toml (adopted tasks only), run that sweep and regenerate the page.
#
# Run:  bash scenarios/results/tune-all.sh        (SWARMCITY=... to use another command)
set -euo pipefail
cd "$(dirname "$0")/../.."
sc=${SWARMCITY:-swarmcity}
common=(
    --popsize 2 --maxiter 10 --duration 600 --seeds 3
    --select 5 --select-seeds 10 --test-seeds 10
    --set log.maps_period_s=600 --set log.scene_period_s=5 --set log.decisions=false
)
road="w1,w2,w3,w4,w5,w6,d_r,kappa,rho_l2,delta_l2"
env="w1,w2,w3,w4,w5,w6,d_r,d_p,rho_p,delta_p"
for task in traffic pedestrians environment; do
    genes=$road
    [ "$task" = environment ] && genes=$env
    $sc tune "scenarios/$task.toml" --genes "$genes" "${common[@]}" \
        --out "scenarios/results/tuned/$task.toml" --work-dir "out/tune-$task"
done
