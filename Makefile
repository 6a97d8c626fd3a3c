# Front door for builds and tests. `make help` lists the targets.
PY      ?= .venv/bin/python
PIO     ?= .venv/bin/pio
JOBS    ?= 2
NATIVE  := build/native
AVR     := build/avr

.PHONY: help build native avr size test test-native test-pio test-python fuzz lint demo clean

help:
	@echo "build        native core, shared library, tests and the AVR firmware"
	@echo "test         every test: native unit tests, short fuzz, pytest, ruff, mypy"
	@echo "demo         the paper's experiments on the simulated robot -> demo-out/"
	@echo "size         flash and SRAM report of firmware.elf"
	@echo "test-pio     pio run -e mega and pio test -e native (PlatformIO, offline via .pio-local)"

build: native avr

native:
	@cmake -S . -B $(NATIVE) -DCMAKE_BUILD_TYPE=Release >/dev/null
	@cmake --build $(NATIVE) -j$(JOBS)

avr:
	@cmake -S . -B $(AVR) -DCMAKE_TOOLCHAIN_FILE=firmware/cmake/avr-gcc.cmake -DCMAKE_BUILD_TYPE=MinSizeRel >/dev/null
	@cmake --build $(AVR) -j$(JOBS)

size: avr
	@$(PY) tools/size_report.py $(AVR)/firmware.elf

test: build size test-native test-pio fuzz test-python lint

test-native: native
	$(NATIVE)/htetro_tests

# A short bounded libFuzzer run of the firmware's frame decoder (needs clang; skipped without it,
# except in strict mode -- HTETRO_STRICT=1, as .ci/run sets it -- where a missing clang++ fails).
CLANGXX ?= clang++
fuzz: native
	@if command -v $(CLANGXX) >/dev/null; then cmake --build $(NATIVE) --target fuzz-run; \
	elif [ -n "$${HTETRO_STRICT:-}" ] && [ "$${HTETRO_STRICT}" != 0 ]; then \
	  echo "fuzz: $(CLANGXX) not installed and HTETRO_STRICT=1: failing instead of skipping" >&2; exit 1; \
	else echo "fuzz: $(CLANGXX) not installed, skipped"; fi

# PlatformIO builds the same firmware (.pio/build/mega/firmware.elf, booted in simavr by pytest)
# and runs the same doctest suite; only failures and the summary are printed.
test-pio:
	@$(PIO) run -e mega -s
	@out=$$($(PIO) test -e native 2>&1); rc=$$?; printf '%s\n' "$$out" | grep -v '\[PASSED\]$$'; exit $$rc

test-python: native
	$(PY) -m pytest -q

lint:
	$(PY) -m ruff check host tests tools protocol bench
	$(PY) -m mypy

demo: build
	$(PY) -m htetro.cli demo --out demo-out

clean:
	rm -rf build .pio/build host/htetro/_native
