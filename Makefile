# stereo2view: set-up, demo, tests. Every target sets itself up (make venv) first.
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.stereo2view-installed
DEMO   ?= demo_out

.PHONY: venv demo test lint docs clean

venv: $(STAMP)

# torch first, pinned: this machine has the 2.13.0 CPU build locally and pip takes it; letting pip
# resolve torch itself could pull a newer multi-GB CUDA build.
$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet torch==2.13.0
	$(BIN)/python -m pip install --quiet -e '.[dev]'
	touch $(STAMP)

demo: venv
	$(BIN)/python -m stereo2view.samples make $(DEMO)
	$(BIN)/stereo2view $(DEMO)/motorcycle_SBS.mp4 --range -40 40 --preset comfort -o $(DEMO)
	$(BIN)/stereo2view $(DEMO)/motorcycle_SBS.mp4 --range -40 40 --views 5 --pack quilt -o $(DEMO)
	$(BIN)/stereo2view $(DEMO)/motorcycle_SBS.mp4 --range -40 40 --export disparity,confidence -o $(DEMO)/exr -q
	$(BIN)/python -m stereo2view.samples score $(DEMO)/exr $(DEMO)/motorcycle_SBS_gt.npz
	@echo
	@echo "demo output in $(DEMO)/:"
	@echo "  motorcycle_SBS.mp4                  the input: a 36-frame SBS pan with signed disparities (-23..+30 px) and audio"
	@echo "  motorcycle_SBS_s2v_sbs.mp4          comfort preset: views 0.25/0.75, half the depth budget, SBS"
	@echo "  motorcycle_SBS_s2v_qs3x2a1.333.mp4  5 views as a Looking Glass quilt"
	@echo "  exr/motorcycle_SBS.NNNNNN.exr       disparityL/R, confidence.L, mask.L per frame"

test: lint
	$(BIN)/python -m pytest -q

lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/python -m mypy
	@# cli/ is installed as stereo2view.cli (package-dir), a layout mypy cannot map: check it in a
	@# tree of links that has the installed layout
	rm -rf .mypy_cache/cli_tree && mkdir -p .mypy_cache/cli_tree/stereo2view
	ln -s $(CURDIR)/stereo2view/* $(CURDIR)/.mypy_cache/cli_tree/stereo2view/
	ln -s $(CURDIR)/cli $(CURDIR)/.mypy_cache/cli_tree/stereo2view/cli
	cd .mypy_cache/cli_tree && $(CURDIR)/$(BIN)/python -m mypy --config-file $(CURDIR)/pyproject.toml -p stereo2view.cli

# docs/images/*.png and docs/gallery.md, regenerated from the embedded sample and ../shared dev data
# (skipped when absent); rerun after the backends or their weights change.
docs: venv
	nice -n 10 $(BIN)/python scripts/make_docs_pictures.py

clean:
	rm -rf $(DEMO) .pytest_cache .ruff_cache
