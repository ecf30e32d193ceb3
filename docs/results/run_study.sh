#!/usr/bin/env bash
# The CPU study of docs/RESULTS.md, stage by stage. Every stage is resumable: rerunning it skips finished runs
# (and finished grid trials) and continues interrupted ones from their last checkpoint. Raw runs go to runs/study/
# (not committed); the per-run summaries (runs/study/*/summary.csv, trials.csv) are copied to docs/results/ when
# published.
#
#   bash docs/results/run_study.sh grid        # Fixed-lr grid search, 4 x 4 pairs, per MPE scenario
#   bash docs/results/run_study.sh adam_grid   # grid-tuned Adam: 4 x 4 pairs of fixed l_c and ||l_a|| with Adam
#   bash docs/results/run_study.sh adam_tuned  # grid-tuned Adam, 5 seeds at each task's best pair
#   bash docs/results/run_study.sh balance     # the balances without m, SGD and Adam, 2 seeds, 5 tasks
#   bash docs/results/run_study.sh lsweep      # fixed Adam and AdaMa on Adam over l in 0.001..0.1, 3 seeds, 5 tasks
#   bash docs/results/run_study.sh mpe         # the paper's methods and Adam, 5 seeds, 4 scenarios
#   bash docs/results/run_study.sh tanh        # Adaptive l_a direction, order 1 vs 2, with a smooth (tanh) critic
#   bash docs/results/run_study.sh m           # predator-prey, m = 40, 50, 60, auto
#   bash docs/results/run_study.sh spread      # mpe2 simple spread (N=3, 25 steps), 400k frames, 5 seeds
#   bash docs/results/run_study.sh mujoco      # HalfCheetah 2x3 and Ant 4x2: MADDPG and DOP x AdaMa, SGD, RMSprop
#   bash docs/results/run_study.sh mujoco_learn  # the learning configs (zoo_configs/*_mujoco.yml), 3e5 steps, 3 seeds
#   bash docs/results/run_study.sh mujoco_floor  # DOP's default in HalfCheetah with a floor on each actor's share
#   bash docs/results/run_study.sh mpe_floor   # the same floor on MADDPG's default in the MPE tasks, with, without, and tuned Adam
#   bash docs/results/run_study.sh ant_state_actors  # a diagnostic: the 4x2 Ant default with actors that read the state
#   bash docs/results/run_study.sh ant_layer_norm  # the 4x2 Ant default with a layer-normalized critic, 3 seeds
#   bash docs/results/run_study.sh ant_no_contact  # the 4x2 Ant default without the contact forces in the observations
#   bash docs/results/run_study.sh mujoco_long  # one seed of the default on to 1e6 steps per robot
#   bash docs/results/run_study.sh mujoco_default  # MADDPG's default as it now is (floored) in HalfCheetah, seeds 1, 2
#   bash docs/results/run_study.sh fig9        # Figure 9 at the learning configs' setting, 1e5 steps, 2 seeds
#   bash docs/results/run_study.sh l2          # a diagnostic: AdaMa with the budget l = 0.02 instead of 0.01
#   bash docs/results/run_study.sh collect     # the figures and tables of docs/RESULTS.md from the finished runs
#   bash docs/results/run_study.sh save        # copy what resumes the study (all but tb/, models, checkpoints) to docs/results/raw
#   bash docs/results/run_study.sh restore     # on a new machine: put docs/results/raw back under runs/study
#
# Budgets (CPU, 2 cores): 1e4 episodes per MPE run, exploration annealed over 2e3 episodes (the paper: 1e4),
# 16 env copies stepped together (16 episodes, then 16 gradient steps). Pass FULL=1 for the configs' own
# budgets (5e4 episodes, exploration over 1e4 episodes, one env), the paper's setting.
# Two stages side by side, one per core: `WORKERS=1 OMP_NUM_THREADS=1 bash docs/results/run_study.sh <stage>` in
# each (a run that one of them trains is locked, and the other goes on to the next). Without OMP_NUM_THREADS=1
# each single-worker run spreads its torch threads over both cores and the two slow each other many times (DOP
# in Ant beside a second run, the untrained policy's 10 evaluation episodes: 139 s, against 13 s with it).
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/../.."
PY=${PY:-.venv/bin/python}  # another interpreter: the tests pass one that only plans the runs (--dry-run)
CONF=docs/results/study_maddpg.yml
# The grid-tuned Adam's best pairs (written by the adam_grid stage).
ADAM_CONF=docs/results/study_adam.yml
OUT=${STUDY_OUT:-runs/study}
GRID_LRS=0.001,0.004,0.007,0.01
ADAM_GRID_LRS=0.001,0.003,0.01,0.03
# The budgets of the l sweep, the common 0.01 first so that a partial sweep already says something.
LSWEEP="0.01 0.03 0.003 0.1 0.001"
declare -A STEPS=([gt]=100000 [cn]=60000 [pp]=200000 [cl]=100000 [mpe2.simple_spread_v3]=200000 [mpe2.simple_spread_v4]=200000)
if [ "${FULL:-0}" = 1 ]; then
    budget() { echo ""; }
    EXPLORE=exploration_episodes=10000
    NENVS=()
else
    budget() { echo "--timesteps ${STEPS[$1]}"; }
    EXPLORE=exploration_episodes=2000
    NENVS=(--n-envs 16)
fi
# Order 2 with the paper's ReLU critic is exactly order 1 (its action Hessian is zero): the `tanh` stage runs it
# with a smooth critic, against order 1 with the same critic.
# mpe2's simple spread: simple_spread_v3 up to mpe2 1.1, simple_spread_v4 from 1.2 on (the same task).
SPREAD=$($PY -c 'import importlib.util as u; print("mpe2.simple_spread_v4" if u.find_spec("mpe2.simple_spread_v4") else "mpe2.simple_spread_v3")')
PAPER_METHODS=adama,fixed,adaptive_direction,adaptive_direction_lookahead,adaptive_magnitude,adagrad
PRACTICE_METHODS=adam,adama_adam
BALANCE_METHODS=adama_tracking,adama_relative,adama_rank,adama_share,adama_adam_tracking,adama_adam_relative,adama_adam_rank,adama_adam_share

case "${1:-}" in
grid)
    for env in gt cn pp cl; do
        $PY -m sb3_adama.experiments grid --env "$env" --conf-file "$CONF" --critic-lrs "$GRID_LRS" \
            --actor-lr-norms "$GRID_LRS" $(budget "$env") "${NENVS[@]}" --hyperparams "$EXPLORE" --workers 2 \
            --output "$OUT/grid" --write-config "$CONF" --no-progress-bar
    done
    ;;
adam_grid)
    # Grid-tuned Adam (issue 15): fixed l_c and ||l_a|| with Adam, 4 x 4 pairs on a half-decade log grid that
    # holds the practitioner's Adam at 0.01 per network (l_c = 0.01, ||l_a|| = 0.01 sqrt(N) = 0.014 to 0.028). Each
    # task's best pair goes into docs/results/study_adam.yml (a copy of the study's config), which adam_tuned reads.
    [ -f "$ADAM_CONF" ] || cp "$CONF" "$ADAM_CONF"
    for env in gt cn pp cl "$SPREAD"; do
        $PY -m sb3_adama.experiments grid --env "$env" --conf-file "$CONF" --method adam_fixed \
            --critic-lrs "$ADAM_GRID_LRS" --actor-lr-norms "$ADAM_GRID_LRS" $(budget "$env") "${NENVS[@]}" \
            --hyperparams "$EXPLORE" --workers "${WORKERS:-2}" --output "$OUT/adam_grid" --no-progress-bar \
            --write-config "$ADAM_CONF"
    done
    ;;
adam_tuned)
    # Grid-tuned Adam, 5 seeds at each task's best pair (written by adam_grid).
    for env in gt cn pp cl "$SPREAD"; do
        $PY -m sb3_adama.experiments run --env "$env" --conf-file "$ADAM_CONF" --methods adam_fixed --seeds 5 \
            $(budget "$env") "${NENVS[@]}" --hyperparams "$EXPLORE" --output "$OUT/adam_tuned" --no-save-model \
            --no-progress-bar --workers "${WORKERS:-2}"
    done
    ;;
lsweep)
    # Robustness to the budget l (issue 15): fixed Adam (l_c = ||l_a|| = l / 2), AdaMa on Adam with eq. (2) and
    # m = "auto", and AdaMa on Adam with the balance chosen by the `balance` stage (NEW_BALANCE=rank, say), 3 seeds.
    # LSWEEP_METHODS=adama_adam_rank (say) runs only those methods: two such commands with disjoint methods may
    # share the output, one per core.
    methods=${LSWEEP_METHODS:-adam_fixed,adama_adam${NEW_BALANCE:+,adama_adam_$NEW_BALANCE}}
    for L in $LSWEEP; do
        half=$($PY -c "print($L / 2)")
        for env in gt cn pp cl "$SPREAD"; do
            common=(--env "$env" --conf-file "$CONF" --seeds 3 $(budget "$env") "${NENVS[@]}" --hyperparams "$EXPLORE"
                    --output "$OUT/lsweep/l_$L" --no-save-model --no-progress-bar --workers "${WORKERS:-2}")
            for method in ${methods//,/ }; do
                if [ "$method" = adam_fixed ]; then
                    rates=("critic_lr=$half" "actor_lr_norm=$half")
                else
                    rates=("l=$L")
                fi
                $PY -m sb3_adama.experiments run "${common[@]}" --methods "$method" --controller "${rates[@]}"
            done
        done
    done
    ;;
balance)
    # Issue 15's screening of the balances without m: every candidate on SGD (l = 0.01) and on Adam (l = 0.02),
    # 2 seeds, in the four scenarios and simple spread (200k frames).
    for env in gt cn pp cl "$SPREAD"; do
        $PY -m sb3_adama.experiments run --env "$env" --conf-file "$CONF" --methods "$BALANCE_METHODS" --seeds 2 \
            $(budget "$env") "${NENVS[@]}" --hyperparams "$EXPLORE" --output "$OUT/balance" --no-save-model \
            --no-progress-bar --workers "${WORKERS:-2}"
    done
    ;;
mujoco_learn)
    # Issue 16: MaMuJoCo at the learning configs (zoo_configs/<algo>_mujoco.yml: one gradient step per env step,
    # 256x256 Adam; Ant with TD3's refinements), 3e5 steps, 3 seeds (SEEDS=), 10 evaluation episodes every 1e4
    # steps, a checkpoint every 5e4: MADDPG with the default controller (AdaMa on Adam, l = 2e-3) and with fixed
    # Adam, DOP with the default controller. A run is 1 to 4 hours on one core (docs/BENCHMARKS.md).
    for env in sb3_adama/HalfCheetah-2x3-v0 sb3_adama/Ant-4x2-v0; do
        common=(--env "$env" --seeds "${SEEDS:-3}" --eval-freq 10000 --eval-episodes 10 --checkpoint-freq 50000
                --output "$OUT/mujoco_learn" --no-save-model --no-progress-bar --workers "${WORKERS:-2}")
        $PY -m sb3_adama.experiments run --algo maddpg --conf-file zoo_configs/maddpg_mujoco.yml "${common[@]}" \
            --methods adama_adam --controller l=0.002
        $PY -m sb3_adama.experiments run --algo maddpg --conf-file zoo_configs/maddpg_mujoco.yml "${common[@]}" \
            --methods adam_fixed
        $PY -m sb3_adama.experiments run --algo dop --conf-file zoo_configs/dop_mujoco.yml "${common[@]}" \
            --methods adama_adam --controller l=0.002
    done
    ;;
mujoco_floor)
    # Issue 16: DOP with the default controller starved one leg's actor in two of its three HalfCheetah seeds
    # (eq. (1) gave it a share of ||l_a|| near 0 from about 3e4 steps on; docs/results/directions.py). The same runs,
    # seeds and settings as mujoco_learn's, with AdaMa(actor_floor=0.5): every actor at least half its even share.
    # Seed 1 (the hind leg starved, 627.6 at 3e5) first, then seed 0 (the front leg, 2,707.9), then seed 2.
    for seed in ${FLOOR_SEEDS:-1 0 2}; do
        $PY -m sb3_adama.experiments run --algo dop --conf-file zoo_configs/dop_mujoco.yml \
            --env sb3_adama/HalfCheetah-2x3-v0 --seeds 1 --first-seed "$seed" --eval-freq 10000 --eval-episodes 10 \
            --checkpoint-freq 50000 --output "$OUT/mujoco_floor" --no-save-model --no-progress-bar --workers 1 \
            --methods adama_adam --controller l=0.002 actor_floor=0.5
    done
    ;;
mpe_floor)
    # Issue 16: would the floor (AdaMa(actor_floor=0.5)) cost anything as MADDPG's default, where no actor starves?
    # The mpe stage's adama_adam (the default) with and without the floor, 5 seeds each, both here, in the four
    # scenarios and mpe2's simple spread: a seed trained again on another machine is another sample of it (the mpe
    # stage's runs were trained on the first machine), so the default is trained again beside the floored runs.
    # Then the strongest baseline beside them, on the same machine: grid-tuned Adam at each task's best pair
    # (adam_grid's, in $ADAM_CONF), 5 seeds, in the four scenarios and mpe2's simple spread.
    for env in gt cn pp cl "$SPREAD"; do
        common=(--env "$env" --seeds 5 $(budget "$env") "${NENVS[@]}" --hyperparams "$EXPLORE" --no-save-model
                --no-progress-bar --workers "${WORKERS:-1}")
        $PY -m sb3_adama.experiments run "${common[@]}" --conf-file "$CONF" --methods adama_adam \
            --output "$OUT/mpe_floor_base"
        $PY -m sb3_adama.experiments run "${common[@]}" --conf-file "$CONF" --methods adama_adam \
            --controller actor_floor=0.5 --output "$OUT/mpe_floor"
    done
    for env in gt cn pp cl "$SPREAD"; do
        $PY -m sb3_adama.experiments run --env "$env" --seeds 5 $(budget "$env") "${NENVS[@]}" --hyperparams "$EXPLORE" \
            --no-save-model --no-progress-bar --workers "${WORKERS:-1}" --conf-file "$ADAM_CONF" --methods adam_fixed \
            --output "$OUT/mpe_floor_adam"
    done
    ;;
ant_state_actors)
    # Issue 16, a diagnostic of what the factorization costs in Ant: the 4x2 default run with every actor reading the
    # global state (the critic's slice) instead of its own 42 local values: not decentralized execution, only what
    # the local observations cost against a single agent that sees everything (docs/results/td3_check.py).
    state=168,273
    layout="dict(agents=['agent_0', 'agent_1', 'agent_2', 'agent_3'], obs_slices=[[$state]] * 4,
        action_slices=[[0, 2], [2, 4], [4, 6], [6, 8]], critic_obs_slice=[$state])"
    $PY -m sb3_adama.experiments run --algo maddpg --conf-file zoo_configs/maddpg_mujoco.yml --env sb3_adama/Ant-4x2-v0 \
        --seeds "${SEEDS:-1}" --eval-freq 10000 --eval-episodes 10 --checkpoint-freq 50000 \
        --output "$OUT/ant_state_actors" --no-save-model --no-progress-bar --workers 1 --methods adama_adam \
        --controller l=0.002 --hyperparams "policy_kwargs=dict(net_arch=[256, 256], activation_fn=nn.ReLU,
        optimizer_class=th.optim.Adam, n_critics=2, agent_layout=$layout)"
    ;;
ant_layer_norm)
    # Issue 16: MADDPG's default in 4x2 Ant walks in one seed of three at the Ant entry (1,264 +- 523 at 3e5; the goal
    # is 2,000), and so does SB3's own fully observing TD3 (one of two). The same runs with layer normalization in
    # the critics (policy_kwargs layer_norm=True: each hidden layer Linear, LayerNorm, ReLU), which keeps TD's
    # targets and gradients on one scale; the default controller as it now is (with its actor floor), 3 seeds
    # (SEEDS=), 3e5 steps, 10 evaluation episodes every 1e4 steps, a checkpoint every 5e4.
    $PY -m sb3_adama.experiments run --algo maddpg --conf-file zoo_configs/maddpg_mujoco.yml --env sb3_adama/Ant-4x2-v0 \
        --seeds "${SEEDS:-3}" --eval-freq 10000 --eval-episodes 10 --checkpoint-freq 50000 \
        --output "$OUT/ant_layer_norm" --no-save-model --no-progress-bar --workers 1 --methods adama_adam_floor \
        --controller l=0.002 --hyperparams "policy_kwargs=dict(net_arch=[256, 256], activation_fn=nn.ReLU,
        optimizer_class=th.optim.Adam, n_critics=2, layer_norm=True)"
    ;;
ant_no_contact)
    # Issue 16: the 4x2 Ant default without the contact forces in what the networks read. Gymnasium's Ant-v5 puts
    # its 78 external contact forces (cfrc_ext: mostly zeros, with spikes at each foot's contact) in the state the
    # critic reads, and MaMuJoCo's Ant puts its agents' bodies' in their local observations (24 of each agent's 42
    # values); Ant-v4's default left them out, and Ant-v2 under mujoco-py 2 read them as zeros (gym issues 1541,
    # 2593), the setting most published Ant curves come from, the original MaMuJoCo's among them (it requires
    # mujoco-py >= 2.1.2.14). With one fully observing TD3 agent Gymnasium's maintainers saw no change of the mean
    # return from them and less variance with them (Gymnasium issue 214): this tests the factorized case. The Ant entry's default with a state of qpos and qvel alone (27 values) and
    # local observations of the same categories less cfrc_ext (18 values); the reward is the same (its contact cost
    # is computed either way), so returns compare. 3 seeds (SEEDS=), 3e5 steps.
    $PY -m sb3_adama.experiments run --algo maddpg --conf-file zoo_configs/maddpg_mujoco.yml --env sb3_adama/Ant-4x2-v0 \
        --seeds "${SEEDS:-3}" --eval-freq 10000 --eval-episodes 10 --checkpoint-freq 50000 \
        --output "$OUT/ant_no_contact" --no-save-model --no-progress-bar --workers 1 --methods adama_adam_floor \
        --controller l=0.002 --env-kwargs include_cfrc_ext_in_observation=False \
        "local_categories=[['qpos', 'qvel'], ['qpos']]"
    ;;
mujoco_long)
    # Issue 16: one seed of the default run (MADDPG, AdaMa on Adam with its actor floor 0.5, l = 2e-3) on to 1e6
    # env steps per robot, where the curve goes; a checkpoint every 5e4 steps, so that the run (6 to 8 hours of one
    # core) resumes.
    for env in sb3_adama/HalfCheetah-2x3-v0 sb3_adama/Ant-4x2-v0; do
        $PY -m sb3_adama.experiments run --algo maddpg --conf-file zoo_configs/maddpg_mujoco.yml --env "$env" \
            --seeds 1 --timesteps 1000000 --eval-freq 20000 --eval-episodes 10 --checkpoint-freq 50000 \
            --output "$OUT/mujoco_long" --no-save-model --no-progress-bar --workers 1 \
            --methods adama_adam_floor --controller l=0.002
    done
    ;;
mujoco_default)
    # Issue 16: MADDPG's goal in 2x3 HalfCheetah (5,000 at 3e5 steps over 3 seeds) was met by the default before the
    # actor floor became part of it (mujoco_learn's adama_adam, actor_floor=0). The default as it now is
    # (adama_adam_floor), the same settings and budget: seeds 1 and 2 here; seed 0 is mujoco_long's run, whose first
    # 3e5 steps are this stage's run for seed 0 (collect's mujoco_default_goal.md reads the three seeds at 3e5). About
    # 2 hours of one core per seed beside a second training.
    for seed in ${DEFAULT_SEEDS:-1 2}; do
        $PY -m sb3_adama.experiments run --algo maddpg --conf-file zoo_configs/maddpg_mujoco.yml \
            --env sb3_adama/HalfCheetah-2x3-v0 --seeds 1 --first-seed "$seed" --timesteps 300000 --eval-freq 20000 \
            --eval-episodes 10 --checkpoint-freq 50000 --output "$OUT/mujoco_default" --no-save-model \
            --no-progress-bar --workers 1 --methods adama_adam_floor --controller l=0.002
    done
    ;;
fig9)
    # Issue 16: the paper's Figure 9 again, at the learning configs' setting (zoo_configs/<algo>_mujoco.yml): SGD,
    # RMSprop and AdaMa on SGD with Table 2's rates (fixed: 1e-3 per network; AdaMa: l = 1e-3, m = 100, alpha
    # 0.99, epsilon 0.05), Adam at the configs' fixed 1e-3 per network and AdaMa on Adam (the default, l = 2e-3),
    # MADDPG and DOP in both robots, 2 seeds (SEEDS=), FIG9_STEPS env steps (default 1e5), 10 evaluation episodes
    # every 1e4 steps. The runs mujoco_learn makes at the same configs and seeds (MADDPG with fixed Adam and with the
    # default, DOP with the default) are not trained again: a run's first 1e5 steps are bit for bit a 1e5-step run
    # (the same evaluations: tests/test_experiments.py), and collect reads them at FIG9_STEPS with --until, so the
    # figure needs mujoco_learn's runs too (their 3 seeds). 28 runs here, about 27 hours of one core at the rates the
    # finished runs took (wall_time_s in their done.json: 1e5 steps are 0.5 to 1 hour for MADDPG, 0.6 to 0.9 hours
    # for DOP in HalfCheetah and 1.4 to 1.9 in Ant).
    for algo in maddpg dop; do
        for env in sb3_adama/HalfCheetah-2x3-v0 sb3_adama/Ant-4x2-v0; do
            common=(--algo "$algo" --env "$env" --conf-file "zoo_configs/${algo}_mujoco.yml" --seeds "${SEEDS:-2}"
                    --timesteps "${FIG9_STEPS:-100000}" --eval-freq 10000 --eval-episodes 10 --checkpoint-freq 50000
                    --output "$OUT/fig9" --no-save-model --no-progress-bar --workers "${WORKERS:-2}")
            fixed=sgd,rmsprop
            [ "$algo" = dop ] && fixed=sgd,rmsprop,adam_fixed  # mujoco_learn has no DOP with fixed Adam
            $PY -m sb3_adama.experiments run "${common[@]}" --methods "$fixed"
            $PY -m sb3_adama.experiments run "${common[@]}" --methods adama \
                --controller l=0.001 m=100 alpha=0.99 epsilon=0.05
        done
    done
    ;;
mpe)
    for env in gt cn pp cl; do
        $PY -m sb3_adama.experiments run --env "$env" --conf-file "$CONF" --methods "$PAPER_METHODS,$PRACTICE_METHODS" \
            --seeds 5 $(budget "$env") "${NENVS[@]}" --hyperparams "$EXPLORE" --output "$OUT/mpe" --no-save-model --no-progress-bar
    done
    ;;
tanh)
    for env in gt cn pp cl; do
        $PY -m sb3_adama.experiments run --env "$env" --conf-file "$CONF" \
            --methods adaptive_direction,adaptive_direction_2nd --seeds 5 $(budget "$env") "${NENVS[@]}" \
            --hyperparams "$EXPLORE" "policy_kwargs=dict(net_arch=[64, 64], activation_fn=nn.Tanh, optimizer_class=th.optim.SGD)" \
            --output "$OUT/tanh" --no-save-model --no-progress-bar
    done
    ;;
m)
    for m in 40 50 60 auto; do
        value=$m
        [ "$m" = auto ] && value="'auto'"
        $PY -m sb3_adama.experiments run --env pp --conf-file "$CONF" --methods adama --seeds 5 $(budget pp) \
            "${NENVS[@]}" --hyperparams "$EXPLORE" \
            "lr_controller_kwargs={'adama': {'l': 0.01, 'm': $value, 'alpha': 0.99, 'epsilon': 0.1}}" \
            --output "$OUT/m_$m" --no-save-model --no-progress-bar
    done
    ;;
spread)
    # 400k frames whatever FULL says: the budget of the peer's published result.
    $PY -m sb3_adama.experiments run --env "$SPREAD" --conf-file "$CONF" --methods adama,adama_adam,adam \
        --seeds 5 --timesteps 400000 "${NENVS[@]}" --hyperparams "$EXPLORE" --output "$OUT/spread" \
        --no-save-model --no-progress-bar
    ;;
l2)
    # AdaMa keeps l_c + ||l_a|| = l; where the grid's best pair sums to more than the paper's l = 0.01 (GT and CN:
    # 0.02), this asks whether the budget, rather than the adaptation, is what AdaMa lacks. (PP's and CL's best
    # pairs sum to 0.011 and 0.008: about l.)
    for env in gt cn; do
        $PY -m sb3_adama.experiments run --env "$env" --conf-file "$CONF" --methods adama --seeds 5 $(budget "$env") \
            "${NENVS[@]}" --hyperparams "$EXPLORE" \
            "lr_controller_kwargs={'adama': {'l': 0.02, 'm': 'auto', 'alpha': 0.99, 'epsilon': 0.1}}" \
            --output "$OUT/l2" --no-save-model --no-progress-bar
    done
    ;;
mujoco)
    # Table 2's settings (zoo_configs/) but for the budget: 3e5 env steps per run (the configs: 2e6), 4 copies
    # stepped together, exploration annealed over 150 episodes (the paper: 1e3, half of the configs' budget), and
    # 10 gradient steps per 1e3 env steps (train_freq 250 steps of the 4 copies) instead of one per episode: 3e3
    # updates in all, where one per episode would be 300 in HalfCheetah, too few for any method to move from its
    # initial policy (in Ant, whose episodes end when it falls, one per episode would make their number depend on
    # the method). A gradient step costs ~5-10 ms and 1e3 env steps ~0.5 s (HalfCheetah) to 1 s (Ant): the extra
    # updates are cheap. Evaluations: 5 episodes every 3e4 steps.
    if [ "${FULL:-0}" = 1 ]; then
        mujoco=(--timesteps 2000000 --eval-freq 100000)
    else
        mujoco=(--timesteps 300000 --eval-freq 30000 --hyperparams exploration_episodes=150 gradient_steps=10
                "train_freq=(250, 'step')")
    fi
    for algo in maddpg dop; do
        for env in sb3_adama/HalfCheetah-2x3-v0 sb3_adama/Ant-4x2-v0; do
            $PY -m sb3_adama.experiments run --algo "$algo" --env "$env" --methods adama,sgd,rmsprop --seeds 3 \
                "${mujoco[@]}" --eval-episodes 5 --n-envs 4 --output "$OUT/mujoco" --no-save-model --no-progress-bar
        done
    done
    ;;
collect)
    # Figures from the runs' evaluations and tensorboard logs (tb/ is not saved: a run restored on another
    # machine is drawn from the digest the save stage kept, scalars.csv and rates.json), tables from their
    # summary.csv. What is not trained yet is left out.
    FIG=docs/results/figures
    TAB=docs/results/tables
    mkdir -p "$FIG" "$TAB"
    plot() { $PY -m sb3_adama.plot --formats png "$@" > /dev/null || true; }
    table() { $PY -m sb3_adama.experiments table "$@" || echo "(no finished run yet)"; }
    # A table read from the runs' logged scalars (their tb/, or the digest `save` keeps): written over only when it
    # has rows, so that on a machine whose runs were restored without their logs (those saved before the digest
    # existed: the MPE stages, tanh, m, l2, spread, mujoco) the committed table stays as it is.
    from_scalars() {
        local target="$1" fresh
        shift
        fresh="$(mktemp)"
        # rows: the table lines less each table's header and separator
        if $PY "$@" > "$fresh" && [ "$(awk '/^\|[-:| ]+$/ {n -= 2} /^\|/ {n++} END {print n + 0}' "$fresh")" -gt 0 ]; then
            mv "$fresh" "$target"
        else
            rm -f "$fresh"
            echo "collect: $target kept as it is (the runs of \`$*\` have no logged scalars here)" >&2
        fi
    }
    MPE=(--env gt,cn,pp,cl)
    [ -f "$TAB/random.md" ] || $PY docs/results/random_baseline.py --env gt cn pp cl "$SPREAD" \
        --episodes 1000 > "$TAB/random.md"
    for env in GoingTogether CooperativeNavigation PredatorPrey Clustering; do
        grid="$OUT/grid/maddpg-sb3_adama-$env-v0-fixed-grid"
        [ -f "$grid/trials.csv" ] && table --grid "$grid" > "$TAB/grid_$env.md"
    done
    if [ -f "$OUT/mpe/summary.csv" ]; then
        plot curves --input "$OUT/mpe" --output "$FIG/paper" --methods "$PAPER_METHODS" "${MPE[@]}"
        plot curves --input "$OUT/mpe" --output "$FIG/practice" --methods adama,fixed,adam,adama_adam "${MPE[@]}"
        plot actor-rates --input "$OUT/mpe" --output "$FIG/rates" --methods adama,adaptive_direction "${MPE[@]}"
        plot rates --input "$OUT/mpe" --output "$FIG/rates" --methods adama,adaptive_magnitude "${MPE[@]}"
        plot critic-contribution --input "$OUT/mpe" --output "$FIG/rates" --methods adama "${MPE[@]}"
        table "$OUT/mpe" --methods "$PAPER_METHODS" "${MPE[@]}" > "$TAB/paper.md"
        table "$OUT/mpe" --methods adama,fixed,adam,adama_adam "${MPE[@]}" > "$TAB/practice.md"
        table "$OUT/mpe" --budget "${MPE[@]}" > "$TAB/mpe_budget.md"
        from_scalars "$TAB/auto_m.md" docs/results/auto_m.py "$OUT/mpe" --methods adama,adaptive_magnitude,adama_adam
        from_scalars "$TAB/contributions.md" docs/results/contributions.py "$OUT/mpe" --methods adama,adama_adam
        $PY docs/results/speed.py "$OUT/mpe" --at 200,500,1000,2000,5000 \
            --methods fixed,adama,adaptive_magnitude,adagrad,adam,adama_adam > "$TAB/speed.md"
    fi
    if [ -f "$OUT/tanh/summary.csv" ]; then
        plot curves --input "$OUT/tanh" --output "$FIG/tanh" "${MPE[@]}"
        table "$OUT/tanh" "${MPE[@]}" > "$TAB/tanh.md"
        table "$OUT/tanh" --budget "${MPE[@]}" > "$TAB/tanh_budget.md"
        plot actor-rates --input "$OUT/tanh" --output "$FIG/tanh" "${MPE[@]}"
        from_scalars "$TAB/tanh_order2.md" docs/results/order2_term.py "$OUT/tanh"
    fi
    m_inputs=() m_labels=()
    for m in 40 50 60 auto; do
        [ -f "$OUT/m_$m/summary.csv" ] && m_inputs+=("$OUT/m_$m") m_labels+=("m = $m")
    done
    if [ ${#m_inputs[@]} -gt 0 ]; then
        labels=$(IFS=,; echo "${m_labels[*]}")
        plot curves $(printf -- '--input %s ' "${m_inputs[@]}") --labels "$labels" --output "$FIG/m"
        plot critic-contribution --input "$OUT/m_auto" --output "$FIG/m" --m 40,50,60
        [ -f "$OUT/m_40/summary.csv" ] && from_scalars "$TAB/contributions_m40.md" docs/results/contributions.py "$OUT/m_40"
        table "${m_inputs[@]}" --labels "$labels" > "$TAB/m.md"
        table "${m_inputs[@]}" --budget > "$TAB/m_budget.md"
    fi
    if [ -f "$OUT/l2/summary.csv" ]; then
        table "$OUT/mpe" "$OUT/l2" --methods adama --labels "AdaMa (l = 0.01),AdaMa (l = 0.02)" --env gt,cn \
            > "$TAB/l2.md"
        table "$OUT/l2" --budget --env gt,cn > "$TAB/l2_budget.md"
        from_scalars "$TAB/l2_auto_m.md" docs/results/auto_m.py "$OUT/l2"
        plot curves --input "$OUT/mpe" --input "$OUT/l2" --methods adama \
            --labels "AdaMa (l = 0.01),AdaMa (l = 0.02)" --output "$FIG/l2" --env gt,cn
    fi
    if [ -f "$OUT/spread/summary.csv" ]; then
        plot curves --input "$OUT/spread" --output "$FIG/spread" --x timesteps
        table "$OUT/spread" > "$TAB/spread.md"
        table "$OUT/spread" --budget > "$TAB/spread_budget.md"
        $PY docs/results/speed.py "$OUT/spread" --x timesteps --at 25000,50000,100000,200000,300000 \
            --methods adama,adam,adama_adam > "$TAB/spread_speed.md"
        from_scalars "$TAB/spread_contributions.md" docs/results/contributions.py "$OUT/spread" --methods adama,adama_adam
        from_scalars "$TAB/spread_auto_m.md" docs/results/auto_m.py "$OUT/spread" --methods adama,adama_adam
    fi
    if [ -f "$OUT/mujoco/summary.csv" ]; then
        plot curves --input "$OUT/mujoco" --output "$FIG/mujoco" --x timesteps
        plot actor-rates rates --input "$OUT/mujoco" --output "$FIG/mujoco" --methods adama
        table "$OUT/mujoco" --digits 1 > "$TAB/mujoco.md"
        table "$OUT/mujoco" --budget > "$TAB/mujoco_budget.md"
        $PY docs/results/speed.py "$OUT/mujoco" --x timesteps --at 0,60000,120000,180000,240000 > "$TAB/mujoco_speed.md"
        from_scalars "$TAB/mujoco_contributions.md" docs/results/contributions.py "$OUT/mujoco" --epsilon 0.05
    fi
    # Issue 15: the balances without m, grid-tuned Adam, the budget sweep.
    [ -f "$OUT/balance/summary.csv" ] && table "$OUT/balance" --methods "$BALANCE_METHODS" --env "gt,cn,pp,cl,$SPREAD" > "$TAB/balance.md"
    for grid in "$OUT"/adam_grid/*-adam_fixed-grid; do
        [ -f "$grid/trials.csv" ] && table --grid "$grid" > "$TAB/adam_grid_$(basename "$grid" -adam_fixed-grid | sed 's/^maddpg-//').md"
    done
    [ -f "$OUT/adam_tuned/summary.csv" ] && table "$OUT/adam_tuned" --env "gt,cn,pp,cl,$SPREAD" > "$TAB/adam_tuned.md"
    [ -d "$OUT/lsweep" ] && $PY docs/results/robustness.py "$OUT/lsweep" --figures "$FIG/lsweep" > "$TAB/lsweep.md"
    # The goal for a default, both parts: the tuned baselines (first part) and the l sweep (second part).
    if [ -f "$OUT/mpe/summary.csv" ] && [ -f "$OUT/adam_tuned/summary.csv" ] && [ -f "$OUT/balance/summary.csv" ]; then
        sweep=()
        [ -d "$OUT/lsweep" ] && sweep=(--sweep "$OUT/lsweep" --sweep-methods adama_adam,adama_adam_rank --fixed adam_fixed)
        $PY docs/results/goal.py --candidate "default (AdaMa on Adam, eq. 2; 5 seeds)=$OUT/mpe:adama_adam" \
            --candidate "rank (2 seeds)=$OUT/balance:adama_adam_rank" \
            --candidate "relative (2 seeds)=$OUT/balance:adama_adam_relative" \
            --candidate "share (2 seeds)=$OUT/balance:adama_adam_share" \
            --baseline "grid-tuned SGD=$OUT/mpe:fixed" --baseline "grid-tuned Adam=$OUT/adam_tuned:adam_fixed" \
            "${sweep[@]}" > "$TAB/goal_so_far.md"
    fi
    # Issue 16: the MuJoCo setting that learns, and the one-agent TD3 check (SB3's TD3 against the package's).
    if [ -d "$OUT/mujoco_learn" ]; then
        $PY docs/results/eval_table.py "$OUT/mujoco_learn" --every 20000 > "$TAB/mujoco_learn.md"
        # The rates the default held and its critic's contribution against m (finished runs; their tensorboard logs).
        # (The runs of sessions 10 to 12 are not in them: their logs went with the machine before digests were kept,
        # and their tables are kept as written then, tables/mujoco_learn_*_first_machine.md.)
        from_scalars "$TAB/mujoco_learn_rates.md" docs/results/auto_m.py "$OUT/mujoco_learn" --methods adama_adam
        from_scalars "$TAB/mujoco_learn_contributions.md" docs/results/contributions.py "$OUT/mujoco_learn" --methods adama_adam
    fi
    # The floor on each actor's share (AdaMa's actor_floor, the default 0.5 since these runs): DOP's HalfCheetah seeds,
    # and MADDPG's default in the MPE tasks with and without it, grid-tuned Adam beside them on the same machine.
    if [ -d "$OUT/mujoco_floor" ]; then
        $PY docs/results/eval_table.py "$OUT/mujoco_floor" --every 20000 > "$TAB/mujoco_floor.md"
        from_scalars "$TAB/mujoco_floor_directions.md" docs/results/directions.py "$OUT/mujoco_floor" --methods adama_adam
    fi
    # The default as it now is (with its actor floor) on to 1e6 steps, one seed per robot: its evaluations every 1e5
    # steps and its split of ||l_a||, a run still training included (how far it has come).
    if [ -d "$OUT/mujoco_long" ]; then
        $PY docs/results/eval_table.py "$OUT/mujoco_long" --every 100000 > "$TAB/mujoco_long.md"
        from_scalars "$TAB/mujoco_long_directions.md" docs/results/directions.py "$OUT/mujoco_long" \
            --methods adama_adam_floor --running
    fi
    # MADDPG's floored default in HalfCheetah, seeds 1 and 2 (seed 0: mujoco_long's first 3e5 steps, above).
    if [ -d "$OUT/mujoco_default" ]; then
        $PY docs/results/eval_table.py "$OUT/mujoco_default" --every 20000 > "$TAB/mujoco_default.md"
        # The goal's three seeds at 3e5 steps: these two and mujoco_long's seed 0 (which trains on, so not summed).
        $PY docs/results/eval_table.py "$OUT/mujoco_default" "$OUT/mujoco_long" --at 300000 \
            --env sb3_adama/HalfCheetah-2x3-v0 > "$TAB/mujoco_default_goal.md"
    fi
    if [ -f "$OUT/mpe_floor/summary.csv" ] && [ -f "$OUT/mpe_floor_base/summary.csv" ]; then
        floor=("$OUT/mpe_floor_base" "$OUT/mpe_floor")
        labels="AdaMa on Adam (actor_floor=0),AdaMa on Adam with actor_floor=0.5 (the default)"
        [ -f "$OUT/mpe_floor_adam/summary.csv" ] && floor+=("$OUT/mpe_floor_adam") && labels+=",grid-tuned Adam"
        $PY -m sb3_adama.experiments table "${floor[@]}" --labels "$labels" --digits 2 > "$TAB/mpe_floor.md"
        from_scalars "$TAB/mpe_floor_base_directions.md" docs/results/directions.py "$OUT/mpe_floor_base" --methods adama_adam
        from_scalars "$TAB/mpe_floor_directions.md" docs/results/directions.py "$OUT/mpe_floor" --methods adama_adam
        if [ -f "$OUT/mpe_floor_adam/summary.csv" ] && [ -f "$OUT/mpe/summary.csv" ]; then
            $PY docs/results/goal.py --candidate "the default (actor_floor=0.5)=$OUT/mpe_floor:adama_adam" \
                --candidate "actor_floor=0 (the default before)=$OUT/mpe_floor_base:adama_adam" \
                --baseline "grid-tuned Adam (this machine)=$OUT/mpe_floor_adam:adam_fixed" \
                --baseline "grid-tuned SGD (the first machine)=$OUT/mpe:fixed" > "$TAB/goal_floor.md"
        fi
    fi
    # The 4x2 Ant default with a layer-normalized critic, by env step, and its seeds' final returns beside the Ant
    # entry's default (mujoco_learn's: without the critic's normalization, trained before the floor).
    if [ -d "$OUT/ant_layer_norm" ]; then
        $PY docs/results/eval_table.py "$OUT/ant_layer_norm" --every 20000 > "$TAB/ant_layer_norm.md"
        if [ -f "$OUT/ant_layer_norm/summary.csv" ] && [ -f "$OUT/mujoco_learn/summary.csv" ]; then
            $PY -m sb3_adama.experiments table "$OUT/mujoco_learn" "$OUT/ant_layer_norm" --env sb3_adama/Ant-4x2-v0 \
                --methods adama_adam,adama_adam_floor --digits 1 --labels "AdaMa on Adam (the Ant entry),AdaMa on Adam \
with actor_floor=0.5 and a layer-normalized critic" > "$TAB/ant_layer_norm_final.md"
        fi
    fi
    # The 4x2 Ant default without the contact forces in the state and the observations, the same way.
    if [ -d "$OUT/ant_no_contact" ]; then
        $PY docs/results/eval_table.py "$OUT/ant_no_contact" --every 20000 > "$TAB/ant_no_contact.md"
        if [ -f "$OUT/ant_no_contact/summary.csv" ] && [ -f "$OUT/mujoco_learn/summary.csv" ]; then
            $PY -m sb3_adama.experiments table "$OUT/mujoco_learn" "$OUT/ant_no_contact" --env sb3_adama/Ant-4x2-v0 \
                --methods adama_adam,adama_adam_floor --digits 1 --labels "AdaMa on Adam (the Ant entry),AdaMa on Adam \
with actor_floor=0.5 without the contact forces" > "$TAB/ant_no_contact_final.md"
        fi
    fi
    # Figure 9 again: the fig9 stage's runs with mujoco_learn's as they stood at FIG9_STEPS (an error says which
    # run is short of it; a method not finished in both is a blank cell and a missing line).
    if [ -f "$OUT/fig9/summary.csv" ] && [ -f "$OUT/mujoco_learn/summary.csv" ]; then
        fig9_methods=sgd,rmsprop,adama,adam_fixed,adama_adam  # the paper's three, then Adam: one order, one colour each
        fig9=(--input "$OUT/fig9" --input "$OUT/mujoco_learn" --output "$FIG/fig9" --x timesteps --formats png
              --until "${FIG9_STEPS:-100000}" --methods "$fig9_methods")
        $PY -m sb3_adama.plot curves rates "${fig9[@]}" > /dev/null || echo "collect: Figure 9 not drawn (above)" >&2
        $PY -m sb3_adama.experiments table "$OUT/fig9" "$OUT/mujoco_learn" --digits 1 --until "${FIG9_STEPS:-100000}" \
            --env sb3_adama/HalfCheetah-2x3-v0,sb3_adama/Ant-4x2-v0 --methods "$fig9_methods" > "$TAB/fig9.md" \
            || echo "collect: Figure 9's table not written (above)" >&2
        $PY docs/results/eval_table.py "$OUT/fig9" --every 10000 > "$TAB/fig9_evals.md"
        from_scalars "$TAB/fig9_directions.md" docs/results/directions.py "$OUT/fig9" --methods adama
    elif [ -f "$OUT/fig9/summary.csv" ]; then
        echo "collect: Figure 9 waits for mujoco_learn's runs (bash docs/results/run_study.sh mujoco_learn)" >&2
    fi
    [ -d "$OUT/td3_check" ] && $PY docs/results/td3_check.py --timesteps 100000 --output "$OUT/td3_check" \
        --table-only > "$TAB/td3_check.md"
    [ -d "$OUT/td3_check_3e5" ] && $PY docs/results/td3_check.py --timesteps 300000 --output "$OUT/td3_check_3e5" \
        --table-only --every 20000 --methods sb3_td3,maddpg_td3,maddpg_td3_whole_obs,maddpg_td3_critic_first \
        > "$TAB/td3_check_3e5.md"
    $PY docs/results/fill_results.py
    ;;
save)
    # Small files only (configs, evaluations, done markers, trials, and what the tables and figures read from the
    # finished runs' tensorboard logs, digested: scalars.csv and rates.json); the Optuna database through SQLite's
    # backup, which is consistent even while a grid worker writes to it.
    # An unfinished run leaves with a portable checkpoint (the model, the env's state and the buffer's actions:
    # tens of MB where its checkpoint is hundreds) and its scalars so far, so that `restore` on another machine
    # continues it: `experiments run` rebuilds the buffer from the actions. A finished run's are removed.
    mkdir -p docs/results/raw
    $PY -m sb3_adama.experiments portable "$OUT"
    $PY docs/results/scalar_digest.py "$OUT"
    tar -C "$OUT" --exclude=tb --exclude=model.zip --exclude='*.db' --exclude=checkpoint --exclude=checkpoint.prev \
        --exclude='checkpoint*.tmp' --exclude='*.tmp' --exclude='.*.checkpoint*' --exclude='.*.lock' -cf - . \
        | tar -C docs/results/raw -xf -
    find "$OUT" -type d -name checkpoint.portable | while read -r portable; do  # its model.zip was left out above
        target="docs/results/raw/${portable#"$OUT"/}"
        rm -rf "$target" && mkdir -p "$(dirname "$target")" && cp -r "$portable" "$target"
    done
    find docs/results/raw -name done.json | while read -r done; do
        rm -rf "$(dirname "$done")/checkpoint.portable" "$(dirname "$done")/scalars_carried.npz"
    done
    find "$OUT" -name '*.db' | while read -r db; do
        target="docs/results/raw/${db#"$OUT"/}"
        mkdir -p "$(dirname "$target")"
        # A backup into the target would change its bytes (SQLite's change counter) even with the same trials:
        # the target is replaced only when its content differs, so that a snapshot commits no unchanged database.
        $PY - "$db" "$target" <<'PY'
import os, sqlite3, sys
source, target = sys.argv[1], sys.argv[2]
fresh = target + ".tmp"
if os.path.exists(fresh):
    os.remove(fresh)
import contextlib
with contextlib.closing(sqlite3.connect(source)) as src, contextlib.closing(sqlite3.connect(fresh)) as dst:
    src.backup(dst)
def dump(path):
    with contextlib.closing(sqlite3.connect(path)) as connection:
        return list(connection.iterdump())
if os.path.exists(target) and dump(target) == dump(fresh):
    os.remove(fresh)
else:
    os.replace(fresh, target)
PY
    done
    ;;
restore)
    mkdir -p "$OUT"
    tar -C docs/results/raw -cf - . | tar -C "$OUT" --skip-old-files -xf -
    ;;
*)
    awk 'NR > 1 && /^#/ {print} /^set /{exit}' "$0"
    exit 1
    ;;
esac
