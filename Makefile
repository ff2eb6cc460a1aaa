# Two commands do everything on a fresh machine:
#   make demo   set up .venv and run the main job
#   make test   set up .venv and run the test suite
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: demo test bench setup clean figures results-tables

$(VENV)/.installed: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	# torch first, pinned to the CPU build, so nothing pulls a CUDA wheel (pyproject only bounds it below;
	# for a CUDA build install that torch here instead). The dev extra adds ray and torchrl (0.15.x,
	# which accepts this torch), so the sweep and TorchRL tests run; the constraint keeps torch as it is.
	$(BIN)/pip install torch==2.13.0
	echo 'torch==2.13.0' > $(VENV)/constraints.txt
	# mujoco as the committed results ran it (4.0.1): a seed fixes the physics only within one version
	echo 'mujoco==4.0.1' >> $(VENV)/constraints.txt
	$(BIN)/pip install -c $(VENV)/constraints.txt -e '.[dev]'
	touch $@

setup: $(VENV)/.installed

# The main job: train AVGM on 2-arm co-lift, evaluate it greedily, record two greedy episodes.
DEMO_RUN := runs/demo_colift_2arms_avgm_$(shell date +%Y%m%d_%H%M%S)
demo: $(VENV)/.installed
	$(BIN)/avgm-arms train configs/colift_2arms.yaml --out $(DEMO_RUN)
	$(BIN)/avgm-arms eval $(DEMO_RUN)
	$(BIN)/avgm-arms record $(DEMO_RUN) --episodes 2 --out $(DEMO_RUN)/greedy.rrd

test: $(VENV)/.installed
	$(BIN)/pytest -q

bench: $(VENV)/.installed
	$(BIN)/python tools/bench_env.py
	$(BIN)/python tools/bench_learners.py
	$(BIN)/python tools/bench_recording.py

clean:
	rm -rf $(VENV) runs

# the co-lift map (issue 27): one tidy table over the tables of its sweeps, so that every key that varies
# across them is a column (ring4_p03_avgm_v3: the AVGM runs of results/colift_avgm_v3's
# 4arms_48k_alone_separate_all, 2026-12-15)
RING_SWEEPS := colift_2arms ring3_p03 ring3_p1 ring4_p03 ring4_p03_avgm_v3 ring3_p3 ring_p03 ring68_p03
COLIFT_MAP := $(foreach s,$(RING_SWEEPS),results/landscape/$(s)/runs.csv)
# the beam's cells: their own table (n_arms means another layout there)
BEAM_SWEEPS := beam4_p03 beam4_p1 beam8 beam12
BEAM_MAP := $(foreach s,$(BEAM_SWEEPS),results/landscape/$(s)/runs.csv)
# the grid's cells at the 330k schedule (gamma 0.9, three updates per episode): their sweeps, and the runs of
# that schedule at P = 0.3 from the grid study (AVGM, QMIX) and the comparison set (QTRAN, MAVEN, QPD, Shapley)
GRID_SWEEPS := grid_lift_p1 grid_pursuit grid_triplelift
GRID_MAP := $(foreach s,$(GRID_SWEEPS),results/landscape/$(s)/runs.csv) results/grid/runs.csv results/paper_baselines/runs.csv
GRID_330K := --where folder=runs,runs_330k_gamma09_upc24,grid_lift --where env_steps=330000
# issue 28's analyses: the credit ablations (their sweeps beside the greedy runs of the same schedule: grid
# lift P = 0.3 in results/grid's runs_330k_gamma09_upc24, co-lift ring (4, 3) in the landscape's AVGM
# sweeps; grid lift P = 0 has its own greedy runs) and the interpretability runs (train.snapshots=10)
ANALYSIS_SWEEPS := grid_credit_p03 grid_credit_p0 colift4_credit interpret scale_lift scale_pursuit grid_zdim_p03
CREDIT_GRID_P0 := results/analysis/grid_credit_p0/runs.csv --where algo=avgm
CREDIT_GRID := results/analysis/grid_credit_p03/runs.csv results/analysis/interpret/runs.csv results/grid/runs.csv
CREDIT_GRID_RUNS := --where algo=avgm --where env.task=grid_lift --where env_steps=330000 --where env.penalty=0.3 \
	--where folder=runs,grid_lift_p03,runs_330k_gamma09_upc24
INTERPRET := results/analysis/interpret/grid_lift_p03.csv,results/analysis/interpret/grid_lift_p03_s1.csv,results/analysis/interpret/grid_lift_p03_s2.csv \
	results/analysis/interpret/colift_3arms.csv,results/analysis/interpret/colift_3arms_s1.csv,results/analysis/interpret/colift_3arms_s2.csv \
	--titles "grid lift, P = 0.3, AVGM (330k)" "co-lift ring (3, 2), P = 0.3, AVGM (16k)"
# the z dimension on grid lift P = 0.3 beside the greedy runs at the default 32 (the paper's): at the ablations'
# code (the interpretability runs) and at c88a01a (the grid study)
ZDIM_GRID := results/analysis/grid_zdim_p03/runs.csv results/analysis/interpret/runs.csv results/grid/runs.csv \
	$(CREDIT_GRID_RUNS)
CREDIT_COLIFT := results/analysis/colift4_credit/runs.csv results/landscape/ring4_p03_avgm_v3/runs.csv results/landscape/ring4_p03_avgm/runs.csv
# scale: grid lift P = 0.3 at the 330k schedule with 8 and 12 agents beside the 3-agent runs of AVGM, QMIX (the
# grid study, at older code: c88a01a), AVGM at today's code (the interpretability runs) and QTRAN (the comparison
# set); the grid study's table does not record env.n_agents (blank: 3)
SCALE_LIFT := results/analysis/scale_lift/runs.csv results/grid/runs.csv results/analysis/interpret/runs.csv \
	results/paper_baselines/runs.csv \
	--where algo=avgm,qmix,qtran --where env.task=grid_lift --where env_steps=330000 --where env.penalty=0.3 \
	--where folder=runs/n8,runs/n12,runs_330k_gamma09_upc24,grid_lift_p03,grid_lift
# and pursuit P = 0.3 with 8 and 12 agents beside the landscape's 4-agent runs of AVGM, QMIX and OW-QMIX
SCALE_PURSUIT := results/analysis/scale_pursuit/runs.csv results/landscape/grid_pursuit/runs.csv \
	--where algo=avgm,qmix,ow_qmix --where env.task=grid_pursuit --where env_steps=330000 --where env.penalty=0.3
# The tidy table of each study (results/STUDY/runs.csv, in git), from its raw run folders, which are not
# in git: a study without any on this disk keeps its table, and a rebuilt table keeps the runs whose
# folders are gone (compare.write_tidy).
STUDIES := paper_baselines colift_2arms colift_2arms_P0 colift_2arms_seed2_diagnosis colift_avgm_v2 colift_avgm_v3 \
	colift_more_arms grid matrix matrix_kofn transfer landscape/eq5/matrix landscape/eq5/matrix_3agents \
	$(addprefix landscape/,$(RING_SWEEPS) $(BEAM_SWEEPS) ring4_p03_avgm ring3_p1_32k $(GRID_SWEEPS)) \
	$(addprefix analysis/,$(ANALYSIS_SWEEPS))
# the columns of the map's tables: final success, return and lone lifts of finished runs
MAP_METRICS := --finished --metric eval_success_rate,eval_return_per_agent,eval_lone_lift_rate
results-tables: $(VENV)/.installed
	for s in $(STUDIES); do if find results/$$s -name metrics.csv | grep -q .; then \
		$(BIN)/avgm-arms compare results/$$s --csv results/$$s/runs.csv > /dev/null || exit 1; fi; done
	$(BIN)/avgm-arms compare $(COLIFT_MAP) --by env.n_arms,env.penalty,algo $(MAP_METRICS) --table results/landscape/colift_map.md --csv results/landscape/colift_map.csv > /dev/null
	$(BIN)/avgm-arms compare $(BEAM_MAP) --by env.n_arms,env.penalty,algo $(MAP_METRICS) --table results/landscape/beam_map.md --csv results/landscape/beam_map.csv > /dev/null
	$(BIN)/avgm-arms compare $(GRID_MAP) $(GRID_330K) --by env.task,env.penalty,algo $(MAP_METRICS) --table results/landscape/grid_map.md --csv results/landscape/grid_map.csv > /dev/null
	$(BIN)/avgm-arms compare results/landscape/grid_map.csv --by env.task,env.penalty,algo $(MAP_METRICS) --last 10 --table results/landscape/grid_map_last10.md > /dev/null
	$(BIN)/avgm-arms compare results/landscape/ring3_p1_32k/runs.csv --by algo $(MAP_METRICS) --table results/landscape/ring3_p1_32k.md > /dev/null
	$(BIN)/avgm-arms compare $(CREDIT_GRID) $(CREDIT_GRID_RUNS) --by avgm.credit,folder $(MAP_METRICS) --table results/analysis/credit_grid.md > /dev/null
	$(BIN)/avgm-arms compare $(CREDIT_GRID) $(CREDIT_GRID_RUNS) --by avgm.credit,folder $(MAP_METRICS) --last 10 --table results/analysis/credit_grid_last10.md > /dev/null
	$(BIN)/avgm-arms compare $(CREDIT_GRID_P0) --by avgm.credit $(MAP_METRICS) --table results/analysis/credit_grid_p0.md > /dev/null
	$(BIN)/avgm-arms compare $(CREDIT_GRID_P0) --by avgm.credit $(MAP_METRICS) --last 10 --table results/analysis/credit_grid_p0_last10.md > /dev/null
	$(BIN)/avgm-arms compare $(CREDIT_COLIFT) --where algo=avgm --by avgm.credit,folder $(MAP_METRICS) --table results/analysis/credit_colift4.md > /dev/null
	$(BIN)/python tools/interpret_avgm.py --draw $(INTERPRET) --table results/analysis/interpret/over_training.md > /dev/null
	$(BIN)/avgm-arms compare $(SCALE_LIFT) --by env.n_agents,algo,folder $(MAP_METRICS) --table results/analysis/scale_lift.md > /dev/null
	$(BIN)/avgm-arms compare $(SCALE_LIFT) --by env.n_agents,algo,folder $(MAP_METRICS) --last 10 --table results/analysis/scale_lift_last10.md > /dev/null
	$(BIN)/avgm-arms compare $(SCALE_PURSUIT) --by env.n_agents,algo $(MAP_METRICS) --table results/analysis/scale_pursuit.md > /dev/null
	$(BIN)/avgm-arms compare $(SCALE_PURSUIT) --by env.n_agents,algo $(MAP_METRICS) --last 10 --table results/analysis/scale_pursuit_last10.md > /dev/null
	$(BIN)/avgm-arms compare $(ZDIM_GRID) --by avgm.z_dim,folder $(MAP_METRICS) --table results/analysis/zdim_grid.md > /dev/null
	$(BIN)/avgm-arms compare $(ZDIM_GRID) --by avgm.z_dim,folder $(MAP_METRICS) --last 10 --table results/analysis/zdim_grid_last10.md > /dev/null

# Every results figure of the docs, each one command over the tidy tables in git (tests/test_figures.py
# runs these lines).
C := $(BIN)/avgm-arms compare
G := results/grid/runs.csv
figures: $(VENV)/.installed
	$(C) results/colift_2arms/runs.csv --by algo --title "Co-lift 2 arms, P = 0.3" --png docs/figures/colift_2arms_curves.png
	$(C) results/colift_2arms/runs.csv $(G) --where folder=runs,runs_150k --where env_steps=16000,150000 --by algo --rows env.task --metric eval_return_per_agent,eval_success_rate,eval_lone_lift_rate --title "P = 0.3: co-lift 2 arms (16k), grid lift (150k)" --png docs/figures/compare_grid_vs_colift_P0.3.png
	$(C) $(G) --where folder=runs_150k --by algo --metric eval_return_per_agent,eval_success_rate,eval_lone_lift_rate --title "Grid lift, P = 0.3, 150k" --png docs/figures/grid_lift_150k_curves.png
	$(C) $(G) --where folder=runs_330k_alone_off_eps231k,runs_330k_policy_all_eps231k --by folder --metric eval_return_per_agent,eval_success_rate,eval_lone_lift_rate --title "Grid lift, AVGM, policy_actions taken / all" --png docs/figures/grid_lift_policy_actions.png
	$(C) $(G) --where folder=runs_330k_policy_all_eps231k,runs_330k_lazy_declared,runs_330k_policy_all_each,runs_330k_policy_all_critic_enc,runs_330k_policy_all_alone_separate,runs_330k_defaults_critic_enc,runs_330k_alone_off_eps231k --by folder --metric eval_return_per_agent --each-seed --target 49 --title "Grid lift P = 0.3, AVGM options" --png docs/figures/grid_lift_options_by_seed.png
	$(C) $(G) --where folder=runs_330k_defaults_critic_enc,runs_330k_critic_enc_upc16,runs_330k_upc16 --where algo=avgm,qmix,ow_qmix --by folder,algo --metric eval_return_per_agent --each-seed --target 49 --title "Grid lift P = 0.3, one or two updates per episode" --png docs/figures/grid_lift_two_updates_by_seed.png
	$(C) $(G) --where folder=runs_330k_upc16,runs_330k_gamma09,runs_330k_replayed_tie --where algo=avgm,qmix --by folder,algo --metric eval_return_per_agent --each-seed --target 49 --title "Grid lift P = 0.3, gamma 0.99 and 0.9" --png docs/figures/grid_lift_gamma_by_seed.png
	$(C) $(G) --where folder=runs_330k_upc16,runs_330k_gamma09,runs_330k_replayed_tie --where algo=avgm,qmix --by folder,algo --metric eval_lone_lift_rate --each-seed --title "Grid lift P = 0.3, lone attacks per agent-step" --png docs/figures/grid_lift_lone_attacks_by_seed.png
	$(C) $(G) --where folder=runs_330k_gamma09,runs_330k_gamma09_tie03,runs_330k_gamma09_upc24 --where algo=avgm,qmix --by folder,algo --metric eval_return_per_agent --each-seed --target 49 --title "Grid lift P = 0.3, gamma 0.9, two or three updates per episode" --png docs/figures/grid_lift_upc24_by_seed.png
	$(C) results/matrix_kofn/runs.csv --where folder=3agents/runs,k2of3/runs,k3of4/runs,k3of8/runs --by algo,avgm.encoder_pool --rows folder --metric eval_success_rate --title "k-of-N matrix games (avgm / blank: the paper's encoder)" --final-png docs/figures/matrix_kofn_success.png
	$(C) results/paper_baselines/runs.csv $(G) --where folder=grid_lift,runs_330k_gamma09_upc24 --by algo --metric eval_return_per_agent --target 49 --title "Grid lift P = 0.3, 330k, gamma 0.9, three updates per episode" --png docs/figures/grid_lift_comparison_set.png
	$(BIN)/python tools/eq5_map.py results/landscape/eq5/matrix/runs.csv --config matrix --out results/landscape/eq5 --png docs/figures/eq5_matrix.png
	$(BIN)/python tools/eq5_map.py results/landscape/eq5/matrix_3agents/runs.csv --config matrix_3agents --out results/landscape/eq5/3agents --png docs/figures/eq5_matrix_3agents.png
	$(C) results/landscape/colift_map.csv --by algo --heatmap env.penalty,env.n_arms --metric eval_success_rate --title "Co-lift, ring" --heatmap-png docs/figures/colift_map_success.png
	$(C) results/landscape/colift_map.csv --by algo --heatmap env.penalty,env.n_arms --metric eval_return_per_agent --title "Co-lift, ring" --heatmap-png docs/figures/colift_map_return.png
	$(C) results/landscape/beam_map.csv --where env.n_arms=4 --by algo --rows env.penalty --metric eval_success_rate --title "Co-lift beam, 4 arms (k = 2), 16k" --final-png docs/figures/beam4_penalty_final.png
	$(C) results/landscape/beam_map.csv --by algo --heatmap env.penalty,env.n_arms --metric eval_success_rate --title "Co-lift, beam (k = N/2), 16k" --heatmap-png docs/figures/beam_map_success.png
	$(C) results/landscape/colift_map.csv --where env.n_arms=2 --by algo --rows env.penalty --metric eval_success_rate --title "Co-lift 2 arms, 16k" --final-png docs/figures/colift_2arms_penalty_final.png
	$(C) results/landscape/colift_map.csv results/landscape/grid_map.csv --where env_steps=16000,330000 --where env.penalty=0.3,1 --where env.task=colift,grid_lift --where env.n_arms=3, --by algo --rows env.task,env.penalty --metric eval_return_per_agent --title "3 agents, any 2 lift, P = 0.3 and 1: co-lift ring (16k), grid lift (330k, gamma 0.9, 3 updates per episode)" --final-png docs/figures/grid_vs_colift_3agents.png
	$(C) results/landscape/grid_map.csv --by algo --rows env.task,env.penalty --metric eval_return_per_agent --title "Grid tasks, 330k (gamma 0.9, 3 updates per episode)" --final-png docs/figures/grid_map_final.png
	$(BIN)/python tools/interpret_avgm.py --draw $(INTERPRET) --png docs/figures/interpret_over_training.png
	$(C) $(CREDIT_GRID) $(CREDIT_GRID_RUNS) --finished --by avgm.credit --metric eval_return_per_agent,eval_success_rate,eval_lone_lift_rate --title "Grid lift P = 0.3, AVGM's credit (blank: greedy, the paper's), 330k" --png docs/figures/credit_ablation_grid_p03.png
	$(C) $(CREDIT_GRID_P0) --finished --by avgm.credit --metric eval_return_per_agent,eval_success_rate,eval_lone_lift_rate --title "Grid lift P = 0, AVGM's credit (greedy: the paper's), 330k (grid_lift_fast_p0)" --png docs/figures/credit_ablation_grid_p0.png
	$(C) $(CREDIT_COLIFT) --where algo=avgm --finished --by avgm.credit --metric eval_success_rate,eval_return_per_agent --title "Co-lift ring (4, 3), P = 0.3, AVGM's credit (blank: greedy, the paper's), 48k" --png docs/figures/credit_ablation_colift4.png
	$(C) $(SCALE_LIFT) --finished --by env.n_agents,folder --rows algo --metric eval_return_per_agent,eval_success_rate --title "Grid lift P = 0.3, 330k, 3 agents (blank: 3), 8 and 12" --png docs/figures/scale_grid_lift.png
	$(C) $(SCALE_PURSUIT) --finished --by env.n_agents --rows algo --metric eval_return_per_agent,eval_success_rate --title "Pursuit P = 0.3, 330k, 4 and 8 agents" --png docs/figures/scale_grid_pursuit.png
	$(C) $(ZDIM_GRID) --finished --by avgm.z_dim,folder --metric eval_return_per_agent,eval_success_rate,eval_lone_lift_rate --title "Grid lift P = 0.3, AVGM's z dimension (blank: 32, the paper's), 330k" --png docs/figures/zdim_grid_p03.png
