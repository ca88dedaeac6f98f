# lgpmarl: `make train` (the main job) and `make test` each install what they need first.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: install test test-slow lint train sweep evaluate reproduce reproduce-large oracle oracle-large oracle-gp oracle-lattice coverage placement placement-large levers levers-large figures swap bench bench-speed bench-lakes bench-generalist generalist bench-train-every compare-gp resolution report docs clean

install: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --upgrade pip
	$(PY) -m pip install -e '.[test,docs,gis]'
	touch $(STAMP)

test: install  ## the test suite (< 15 min on 2 cores)
	$(PY) -m pytest -q

test-slow: install  ## the slow checks: the learning check (trains experiment=quick, compares with the baselines), CLI runs end to end
	$(PY) -m pytest -q -m slow

lint: install
	$(VENV)/bin/ruff check lgpmarl tests train.py evaluate.py plan.py

train: install  ## the main job: a quick training run of 3 agents with the mu reward
	$(PY) train.py agents=3 reward=mu experiment=quick

sweep: install  ## fleet sizes x rewards x benchmarks, two runs at a time
	$(PY) train.py -m hydra/launcher=joblib_local agents=1,2,3 reward=mu,sigma benchmark=wqp,algae

evaluate: install  ## baselines on held-out missions (add checkpoint=<run dir> for the DQN policy)
	$(PY) evaluate.py

reproduce: install  ## the results tables from the shipped policies: the paper's recipe (policies/), then the seek recipe's algae cells (policies/seek/) -> results/grid/, results/grid_seek/
	$(PY) -m lgpmarl.studies.reproduce --episodes 300 --out results/grid
	$(PY) -m lgpmarl.studies.reproduce --recipe seek --benchmarks algae --episodes 300 --out results/grid_seek

reproduce-large: install  ## the 150x121 cells (3 vehicles, window policies) beside the baselines, then the seek recipe's algae cell -> results/grid_150x121/, results/grid_150x121_seek/
	$(PY) -m lgpmarl.studies.reproduce --map 150x121 --agents 3 --num-envs 20 --episodes 300 --out results/grid_150x121
	$(PY) -m lgpmarl.studies.reproduce --recipe seek --map 150x121 --benchmarks algae --agents 3 --num-envs 20 --episodes 300 \
		--out results/grid_150x121_seek

oracle: install  ## each cell's sample budget placed evenly over the lake or the field, beside the grid -> results/oracle/
	$(PY) -m lgpmarl.studies.oracle --episodes 300 --grid results/grid --out results/oracle

oracle-large: install  ## the same for the 150x121 cells (3 vehicles), beside make reproduce-large -> results/oracle_150x121/
	$(PY) -m lgpmarl.studies.oracle --map 150x121 --agents 3 --episodes 300 --grid results/grid_150x121 --out results/oracle_150x121

oracle-gp: install  ## the model lever: local-GP variants (spacing, lengthscale, fusion) on the same placed samples of the algae cells -> results/oracle_gp/, results/oracle_150x121_gp/
	$(PY) -m lgpmarl.studies.oracle --benchmark algae --agents 1 2 3 --episodes 300 --models local \
		--gp default spacing_m=1450 spacing_m=1160 --grid results/grid --out results/oracle_gp
	$(PY) -m lgpmarl.studies.oracle --map 150x121 --benchmark algae --agents 3 --episodes 300 --models local \
		--gp default spacing_m=1450 spacing_m=2900 lengthscale_max_m=1450,lengthscale_m=1450 fusion=informed \
		spacing_m=1450,fusion=informed --grid results/grid_150x121 --out results/oracle_150x121_gp

oracle-lattice: install  ## the covering lattice of local GPs (gp.lattice=cover) on the oracle's placed samples, and on 150x121 the first centroid moved -> results/oracle_lattice/, results/oracle_150x121_lattice/
	$(PY) -m lgpmarl.studies.oracle --map 150x121 --benchmark algae --agents 3 --episodes 300 --models local \
		--gp default lattice=cover offset_m=1434 spacing_m=1450,lattice=cover --grid results/grid_150x121 --out results/oracle_150x121_lattice
	$(PY) -m lgpmarl.studies.oracle --benchmark algae --agents 1 2 3 --episodes 300 --models local --gp default lattice=cover \
		--grid results/grid --out results/oracle_lattice

coverage: install  ## the share of each map's water (and of the held-out blooms) that no local GP covers, at the paper's spacing and at 1 450 m, from the paper's first centroid and from 1 434 m, on the paper's lattice and the covering one -> results/coverage/
	$(PY) -m lgpmarl.studies.coverage --maps 58x38 150x121 --spacing 2030 1450 --offset 870 1434 --lattice grid cover --episodes 300 --out results/coverage

placement: install  ## where the samples go on algae: each planner's share on the blooms, their rim and clear water, beside the even survey and the bloom placement; the paper's policies, then the seek recipe's with every planner under prefer_new -> results/placement/, results/placement_seek/
	$(PY) -m lgpmarl.studies.placement --agents 1 2 3 --episodes 300 --out results/placement
	$(PY) -m lgpmarl.studies.placement --policies policies/seek --prefer-new --agents 1 2 3 --episodes 300 --out results/placement_seek

placement-large: install  ## the same on 150x121 (3 vehicles): the paper's policy, then the seek recipe's with every planner under prefer_new -> results/placement_150x121/, results/placement_150x121_seek/
	$(PY) -m lgpmarl.studies.placement --map 150x121 --agents 3 --num-envs 20 --episodes 300 --out results/placement_150x121
	$(PY) -m lgpmarl.studies.placement --policies policies/seek --prefer-new --map 150x121 --agents 3 --num-envs 20 \
		--episodes 300 --out results/placement_150x121_seek

levers: install  ## the levers of 'seek the blooms': the quick protocol's policies/levers/ (1, 2, 3 vehicles), then the grid's 1- and 2-vehicle algae policies flown with the new consensus, beside the baselines and the oracle, two evaluation seeds -> results/levers/
	for n in 3 1 2; do $(PY) -m lgpmarl.studies.levers --policies policies/levers --agents $$n --seeds 0 1 --episodes 300 \
		--fly-prefer-new --out results/levers/quick_algae_n$$n || exit 1; done
	for n in 1 2; do $(PY) -m lgpmarl.studies.levers --policies policies --reward mu --agents $$n --seeds 0 1 --episodes 300 \
		--fly-prefer-new --out results/levers/grid_algae_n$$n || exit 1; done

levers-large: install  ## the quick protocol's 150x121 policies (policies/levers/, then the spacing lever's policies/levers/spacing/, each on its own model) beside the baselines and the oracle, two evaluation seeds -> results/levers/quick_algae_n3_150x121/, spacing_algae_n3_150x121/
	$(PY) -m lgpmarl.studies.levers --policies policies/levers --map 150x121 --agents 3 --seeds 0 1 --episodes 300 --num-envs 20 \
		--fly-prefer-new --oracle results/oracle_150x121/summary.json --out results/levers/quick_algae_n3_150x121
	$(PY) -m lgpmarl.studies.levers --policies policies/levers/spacing --map 150x121 --agents 3 --seeds 0 1 --episodes 300 --num-envs 20 \
		--fly-prefer-new --oracle results/oracle_150x121_gp/summary.json --out results/levers/spacing_algae_n3_150x121

figures: install  ## the uncertainty table, local vs global GP on D-DQL samples, mu vs sigma -> results/figures/
	$(PY) -m lgpmarl.studies.figures --grid results/grid --out results/figures

swap: install  ## path or model? WQP 1 vehicle: D-DQL's and EG-PSO's samples in both models -> results/swap/
	$(PY) -m lgpmarl.studies.swap --checkpoint policies/wqp_paper_n1_mu_s0.pt --checkpoint policies/ablations/wqp_paper_n1_mu_nstep5_s0.pt \
		--episodes 300 --seed 0 --out results/swap/wqp_paper_n1_seed0

bench: install  ## throughput benchmarks -> bench/results.json
	$(PY) -m lgpmarl.studies.bench

#: The commit the speed rows compare with: the last one before the issue's work of 2026-12-25.
SPEED_BASELINE ?= 8a6fba7
bench-speed: install  ## env steps/s, learner and training frames/s of this checkout against $(SPEED_BASELINE), paired -> bench/speed.json
	test -d bench/baseline || git worktree add --detach bench/baseline $(SPEED_BASELINE)
	git -C bench/baseline checkout --quiet --detach $(SPEED_BASELINE)
	$(PY) -m lgpmarl.studies.speed --baseline bench/baseline

report: install  ## README's headline table, the results pages and the config reference, from the data files
	$(PY) -m lgpmarl.studies.report

docs: install  ## the documentation site -> site/ (fails on any warning)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict

bench-lakes: install  ## large lakes: env cost and memory against water cells, training frames/s 150x121 vs 58x38 -> bench/lakes/
	$(PY) -m lgpmarl.studies.lakes --eval-missions 300

bench-generalist: install  ## training frames/s on many generated lakes against one 58x38 lake, window view, alternated -> bench/generalist.json
	$(PY) -m lgpmarl.studies.generalist --speed 2

generalist: install  ## the generalist policies on unseen lakes x fleets beside every baseline -> results/generalist_<benchmark>/
	$(PY) -m lgpmarl.studies.generalist --policy policies/generalist_algae.pt

bench-train-every: install  ## training frames/s at one gradient step per 10 and per 20 mission-steps, default and window configs, alternated -> bench/train_every/fps.json
	$(PY) -m lgpmarl.studies.train_every fps --out bench/train_every/fps.json

compare-gp: install  ## local vs global GP (and kNN, tree) on the same samples, paper scenario -> bench/gp_compare_paper/
	$(PY) -m lgpmarl.studies.gp_compare --fit adam --out bench/gp_compare_paper

resolution: install  ## the baselines on the same lake at 290 m and 102.4 m cells, EG-PSO on other lakes -> results/metres/
	for b in algae wqp; do for m in 58x38 150x121; do \
		$(PY) evaluate.py benchmark=$$b benchmark.map=$$m agents=3 "planners=[lmpp,rwpp,pso]" episodes=300 \
			num_envs=$$([ $$m = 58x38 ] && echo 50 || echo 10) seed=0 fit=adam out=results/metres/$${b}_$${m}_n3 || exit 1; done; done
	for lake in ellipse40x30 L50x60; do for b in algae wqp; do for s in paper open; do \
		$(PY) evaluate.py benchmark=$$b benchmark.scenario=$$s benchmark.map=examples/lakes/$$lake.csv benchmark.cell_m=290 \
			agents=3 "planners=[lmpp,pso]" episodes=100 num_envs=50 seed=0 fit=adam out=results/metres/lakes/$${lake}_$${b}_$$s || exit 1; \
		done; done; done
	$(PY) -m lgpmarl.studies.resolution --results results/metres

clean:
	rm -rf outputs multirun .pytest_cache
