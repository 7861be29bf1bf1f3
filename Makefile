# Two entry points for a fresh machine (see README.md): `make run` and `make test`.
# Each creates the local virtual environment .venv if it is missing.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: run test lint bench firmware clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# Main job: the paper reproduction study into results/larmbot_paper/ (report.html, figures, tables).
run: $(STAMP)
	$(BIN)/cauto-opt study run studies/larmbot_paper.toml

# Lint and the whole test suite (what CI runs).
test: $(STAMP)
	$(BIN)/ruff check cauto_opt tests
	MPLBACKEND=Agg $(BIN)/python -m pytest -n 2 --durations=15

bench: $(STAMP)
	$(BIN)/cauto-opt bench --json

# Servo board firmware (gcc-avr, avr-libc): build/firmware/servo_board.hex, prints flash/RAM use.
firmware: $(STAMP)
	$(BIN)/cauto-opt firmware build --out build/firmware

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
