# bakekit: `make demo` and `make test` do all the set-up on a fresh machine.
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
BAKEKIT := $(VENV)/bin/bakekit
STAMP  := $(VENV)/.installed
TEST_STAMP := $(VENV)/.installed-test
JOBS   ?= 2

.PHONY: demo test bench samples clean lock gl-deps

$(VENV)/bin/python:
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade "pip>=23.2"

$(STAMP): pyproject.toml requirements.lock setup.py bakekit/_objparse.c | $(VENV)/bin/python
	$(PIP) install --quiet -c requirements.lock -e .
	touch $@

$(TEST_STAMP): pyproject.toml requirements.lock setup.py bakekit/_objparse.c | $(VENV)/bin/python
	$(PIP) install --quiet -c requirements.lock -e ".[test]"
	touch $(STAMP) $@

# Mesa's EGL for the real-OpenGL tests: present on these machines; installed where missing (Debian).
gl-deps:
	@if ! ldconfig -p | grep -q libEGL_mesa; then \
	  echo "installing Mesa EGL (libegl1 libegl-mesa0 libgl1-mesa-dri libgl1)"; \
	  (apt-get update -qq && apt-get install -y -qq libegl1 libegl-mesa0 libgl1-mesa-dri libgl1) >/dev/null \
	    || echo "could not install Mesa EGL; real-OpenGL tests will skip (or fail with BAKEKIT_REQUIRE_GL=1)"; \
	fi

demo: $(TEST_STAMP) gl-deps  # the ibl sample renders with moderngl (test extra) on Mesa EGL
	$(MAKE) --no-print-directory -C samples BAKEKIT=$(abspath $(BAKEKIT)) PYTHON=$(abspath $(PY)) OUT=$(abspath out) demo

test: $(TEST_STAMP) gl-deps
	$(PY) -m pytest -n $(JOBS) --dist loadfile -q

bench: $(TEST_STAMP)
	$(BAKEKIT) bench --output bench-out

samples: $(STAMP)
	$(PY) samples/make_samples.py

lock: | $(VENV)/bin/python
	$(PIP) install --quiet -e ".[test]"
	(head -n 2 requirements.lock; $(PIP) freeze --exclude-editable | grep -v '^bakekit') > requirements.lock.new
	mv requirements.lock.new requirements.lock

clean:
	rm -rf out bench-out .pytest_cache
