# usv-formation: the two commands a user needs are `make demo` and `make test`.
# Both run `make setup` first, which creates or updates .venv with pinned versions.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.setup-stamp
PACKAGES := usv_plant_sim usv_formation_msgs_py usv_formation_control
PKG_FILES := $(foreach p,$(PACKAGES),$(p)/setup.py $(p)/setup.cfg $(p)/package.xml)
OUT ?= out

.PHONY: setup demo test test-slow bench clean

setup: $(STAMP)

$(STAMP): requirements.txt $(PKG_FILES)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
	    $(foreach p,$(PACKAGES),-e ./$(p))
	@touch $(STAMP)

demo: setup
	$(VENV)/bin/usv-formation sim scenarios/case1_sinusoid.yaml --out $(OUT)/case1_sim

test: setup
	$(PY) -m pytest -m "not slow" tests

test-slow: setup
	$(PY) -m pytest -m slow tests

bench: setup
	@for b in bench/bench_*.py; do echo "== $$b"; $(PY) $$b || exit 1; done

clean:
	rm -rf $(OUT) build install log .pytest_cache
