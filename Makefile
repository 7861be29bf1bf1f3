# Two entry points for a fresh machine (see README.md): `make run` and `make test`.
# Each creates the local virtual environment .venv if it is missing.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-stamp

.PHONY: run test deps-system lint bench firmware clean docs

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -e '.[test]'
	touch $(STAMP)

# Main job: the paper reproduction study into results/larmbot_paper/ (report.html, figures, tables).
run: $(STAMP)
	$(BIN)/cauto-opt study run studies/larmbot_paper.toml

# System packages of the firmware build and the hardware-in-the-loop tests (tests/test_firmware*.py,
# tests/test_stream_sim.py), and headless Chromium for the report's browser test: each CHECK:PACKAGE pair is a command on PATH or a file, and the Debian
# package that provides it. Only what is missing is installed, and only as root with apt-get
# (DEPS_SYSTEM_INSTALL=no: never install, only report); otherwise the missing pieces are printed
# loudly and those tests are skipped (the test run ends with the list of skipped tests and why).
SYSTEM_DEPS ?= avr-gcc:gcc-avr avr-objcopy:binutils-avr avr-size:binutils-avr /usr/lib/avr/include/avr/io.h:avr-libc \
	simavr:simavr /usr/include/simavr/sim_avr.h:libsimavr-dev /usr/include/libelf.h:libelf-dev \
	pkg-config:pkg-config make:make cc:gcc /usr/include/stdio.h:libc6-dev chromium:chromium
SYSTEM_DEPS_EXTRA ?= libsimavrparts1
DEPS_SYSTEM_INSTALL ?= auto

deps-system:
	@missing=""; packages=""; \
	for pair in $(SYSTEM_DEPS); do \
		check=$${pair%%:*}; pkg=$${pair#*:}; \
		case "$$check" in /*) [ -e "$$check" ] ;; *) command -v "$$check" >/dev/null 2>&1 ;; esac \
			|| { missing="$$missing $$check"; case " $$packages " in *" $$pkg "*) ;; *) packages="$$packages $$pkg" ;; esac; }; \
	done; \
	if [ -z "$$missing" ]; then echo "deps-system: firmware toolchain and simavr present"; exit 0; fi; \
	case " $$packages " in *" libsimavr-dev "*|*" simavr "*) packages="$$packages $(SYSTEM_DEPS_EXTRA)" ;; esac; \
	if [ "$(DEPS_SYSTEM_INSTALL)" != no ] && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		echo "deps-system: missing$$missing; installing$$packages"; \
		export DEBIAN_FRONTEND=noninteractive; \
		apt-get update && apt-get install -y --no-install-recommends $$packages; \
	else \
		echo "" >&2; \
		echo "******** deps-system: MISSING:$$missing" >&2; \
		echo "******** the tests that need them (firmware, hardware in the loop, the report in a browser) will be SKIPPED (listed at the end of the run)." >&2; \
		echo "******** To run them, install (Debian/Ubuntu, as root): apt-get install$$packages" >&2; \
		echo "" >&2; \
	fi

# Lint and the whole test suite (what CI runs); the system packages first where they can be
# installed. The run ends with the list of skipped tests and the reason of each (-rs).
test: $(STAMP) deps-system
	$(BIN)/ruff check cauto_opt tests
	MPLBACKEND=Agg $(BIN)/python -m pytest -n 2 --durations=15 -rs

bench: $(STAMP)
	$(BIN)/cauto-opt bench --json

# Servo board firmware (gcc-avr, avr-libc): build/firmware/servo_board.hex, prints flash/RAM use.
firmware: $(STAMP)
	$(BIN)/cauto-opt firmware build --out build/firmware

# API reference (from the docstrings) and CLI reference (from the parsers), built offline with
# Sphinx into docs/site/_build/html (open docs/site/_build/html/index.html).
docs: $(STAMP)
	MPLBACKEND=Agg $(BIN)/python -m sphinx -W --keep-going -j 1 -b html docs/site docs/site/_build/html

clean:
	rm -rf $(VENV) .pytest_cache build *.egg-info
