# rfl_codegen: `make demo` and `make test` do all the set-up (they create .venv).
PYTHON ?= python3
VENV   ?= .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp
ROBOTS := pendulum1 exo4

.PHONY: demo test generate check-generated bench mutation lint clean venv

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	touch $(STAMP)

## demo: generate C for the paper robots, compile it, cross-check it, print op counts
demo: $(STAMP)
	$(PY) -m rfl_codegen.demo

## test: the whole suite on every core (PYTEST_ARGS="" runs it serially; compilers and emulators skip unless RFL_REQUIRE_TOOLCHAINS=1)
PYTEST_ARGS ?= -n auto --dist loadgroup
test: $(STAMP)
	$(PY) -m pytest -q $(PYTEST_ARGS)

## generate: regenerate the committed output in generated/
generate: $(STAMP)
	$(PY) -m rfl_codegen.codegen.bundled generated

## check-generated: fail if generated/ is stale against specs and generator
check-generated: $(STAMP)
	$(VENV)/bin/rfl-codegen check generated

## bench: benchmarks that print tables (not timed tests); the speed table last
bench: $(STAMP)
	$(PY) benchmarks/model_build.py
	$(PY) benchmarks/opcount_scaling.py
	$(PY) benchmarks/sim_speed.py
	$(PY) benchmarks/sweep_speed.py
	$(PY) benchmarks/sweep_campaign.py
	$(PY) benchmarks/certificate.py
	$(PY) benchmarks/certificate_arms.py
	$(PY) benchmarks/orbit_remainder.py
	$(PY) benchmarks/equilibrium_slack.py
	$(PY) benchmarks/exo4_readings.py
	$(PY) benchmarks/speed.py
	$(PY) benchmarks/speed.py --robots puma560,exo4 --fp-contract

## mutation: would the tests catch a broken certificate? nineteen hand-written edits (issue 25's six and thirteen more), then mutmut over certify/ (hours; not in CI)
mutation: $(STAMP)
	$(PY) -m pip install --quiet -e '.[mutation]'
	$(PY) benchmarks/mutation.py edits
	$(PY) benchmarks/mutation.py mutmut $(MUTATION_ARGS)

lint: $(STAMP)
	$(VENV)/bin/ruff check rfl_codegen tests benchmarks

clean:
	rm -rf $(VENV) build .pytest_cache
