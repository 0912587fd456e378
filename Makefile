# make setup : create .venv/ and build the workspace into install/ (idempotent)
# make demo  : set up if needed, run the default virtual RTHS, print where its report is
# make test  : set up if needed, run the whole test suite (two pytest-xdist workers, a file
#              each at a time: module fixtures are built once)
# make bench : lock-step loop rate against a bare rclpy ring; the OpenSees NS's cost per step
# make bench-sweep : wall time of the rths compare defaults, the engine against the one before
# make bench-realtime : ten real-time runs of the default frame at 1024 Hz, each checked
# make bench-soak : a 10-minute real-time run at 1024 Hz (misses, missing steps, memory)
SHELL := /bin/bash
SOURCES := $(shell find src -type f \( -name '*.py' -o -name '*.xml' -o -name '*.cfg' -o -name '*.yaml' -o -name '*.txt' -o -name '*.json' \)) requirements.txt colcon.meta

.PHONY: setup demo test bench bench-driver bench-sweep bench-realtime bench-soak clean
setup: install/.built

install/.built: $(SOURCES) scripts/setup.sh
	bash scripts/setup.sh
	touch $@

demo: setup
	source env.sh && rths run two_story_el_centro

test: setup
	source env.sh && python -m pytest -q -n 2 --dist loadfile --durations=30 test

bench: setup
	source env.sh && python benchmarks/loop_rate.py
	source env.sh && python benchmarks/opensees_rate.py

bench-driver: setup
	source env.sh && python benchmarks/driver_rate.py --plain

bench-sweep: setup
	source env.sh && python benchmarks/compare_sweep.py

bench-realtime: setup
	source env.sh && python benchmarks/realtime_runs.py --runs 10 --seconds 20

bench-soak: setup
	source env.sh && python benchmarks/realtime_runs.py --runs 1 --seconds 600

clean:
	rm -rf build install log runs
