# capsule-fem: the two commands of the README (plus validate/bench).
#   make demo  -- set up .venv (if missing) and run the main example
#   make test  -- set up .venv (if missing) and run the test suite
#   make docs  -- build the documentation site into site/ (installs the docs extra)
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
DOCS_STAMP := $(VENV)/.installed-docs

.PHONY: demo test docs validate bench setup clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	@$(PY) -c "from capsule_fem.pictures.render import check_renderer; ok, msg = check_renderer(); print('off-screen renderer: ok' if ok else 'WARNING (pictures unavailable): ' + msg)"
	touch $(STAMP)

setup: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q -m "not slow" tests

$(DOCS_STAMP): $(STAMP)
	$(PY) -m pip install --quiet -e '.[docs]'
	touch $(DOCS_STAMP)

# the documentation site in site/; --strict: any warning (a broken link, a docstring the
# API reference cannot parse) fails the build
docs: $(DOCS_STAMP)
	NO_MKDOCS_2_WARNING=1 $(VENV)/bin/mkdocs build --strict --quiet

validate: $(STAMP)
	$(PY) -m pytest -q -m slow tests

demo: $(STAMP)
	$(PY) examples/demo.py

bench: $(STAMP)
	for b in benchmarks/*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) runs build site *.egg-info
