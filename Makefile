# ARMOR: one entry point for set-up, tests, demo, benchmarks and the workstation jobs.
# `make test` and `make demo` each do their own set-up, so on a fresh machine each is one command.

PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.setup-stamp
NODE_STAMP := node_modules/.setup-stamp

.PHONY: setup test lint bench soak demo eval clean install-runtime install-service cad wiring firmware flash flash-all

# The virtual environment is rebuilt only when the dependency files change. The two distributions,
# armor-runtime (host/, what the Jetson installs) and armor-train (training/, the workstation side,
# which depends on it), are installed editable together, so pip takes the runtime from this checkout.
# --no-cache-dir: the environment is about 4 GB, and pip's cache would hold another copy of every
# downloaded wheel on the same disk (a CI run once failed with "No space left on device" here).
$(STAMP): host/pyproject.toml training/pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python -m pip install -q --no-cache-dir --upgrade pip setuptools wheel
	$(BIN)/python -m pip install -q --no-cache-dir -e ./host -e './training[dev]'
	touch $(STAMP)

# Node.js packages (the MicroPython WebAssembly interpreter used by the firmware tests).
$(NODE_STAMP): package.json package-lock.json
	npm ci --silent --no-audit --no-fund
	touch $(NODE_STAMP)

setup: $(STAMP) $(NODE_STAMP)

# The suite runs on up to four workers (one per core); each test module stays on one worker, so a
# module's fixtures are built once. `make test PYTEST_WORKERS=0` runs it in this process instead.
PYTEST_WORKERS ?= $(shell n=$$(nproc 2>/dev/null || echo 1); [ $$n -gt 4 ] && n=4; echo $$n)
test: setup
	$(BIN)/python -m pytest -q -n $(PYTEST_WORKERS) --dist loadscope

lint: setup
	$(BIN)/ruff check .

bench: setup
	$(BIN)/python -m benchmarks

# The whole runtime on ten emulated boards for 10 minutes at 10x their rate, with unplugs, garbage
# and a reboot every minute (docs/ingest.md, "Soak"); figures printed and in build/soak.json.
SOAK_MINUTES ?= 10
soak: setup
	$(BIN)/python tests/ingest/soak.py --minutes $(SOAK_MINUTES) --json build/soak.json

# The closed loop with no hardware (docs/demo.md): simulated GR1 and boards, the real runtime and
# the shipped model; pictures, summary and an MCAP recording in build/demo.
demo: setup
	$(BIN)/armor demo --out build/demo

# Printed parts (hardware/README.md): STEP + STL of every part, print table, placements and
# per-arm assemblies in build/cad; then the harness drawings, BOM and budgets in build/wiring.
# The tracked copy in hardware/wiring is regenerated only on purpose: `make wiring`.
cad: setup
	$(BIN)/python -m hardware.cad --out build/cad
	$(BIN)/python -m hardware.wiring --out build/wiring

wiring: setup
	$(BIN)/python -m hardware.wiring --out hardware/wiring

# The architecture figure (docs/architecture.md) from its Graphviz source; needs `dot` (graphviz).
.PHONY: docs-figures
docs-figures:
	dot -Tsvg docs/images/architecture.dot -o docs/images/architecture.svg

# The evaluation report (docs/evaluation.md): every method x rig on 200 rebuilt test sequences
# plus 40 of each scene family, open- and closed-loop; rewrites docs/results.md and its plots
# and prints its run time. Pass the policies to measure: make eval EGO_MODEL=... EXO_MODEL=...
# (EVAL_SOURCE="--data build/data" reads a dataset's test split instead of rebuilding run 0's).
EGO_MODEL ?= host/armor_runtime/models/armor_small.onnx
EXO_MODEL ?= training/armor_train/models/armor_small_exo.onnx
EVAL_SOURCE ?= --run-seed 0
EVAL_ARGS ?= --sequences 200 --families all --family-sequences 40 --sampling-time 0.5
eval: setup
	@start=$$(date +%s); \
	$(BIN)/armor-train eval $(EVAL_SOURCE) --ego-model $(EGO_MODEL) --exo-model $(EXO_MODEL) $(EVAL_ARGS) \
	  --report docs/results.md --quiet && \
	echo "make eval: $$(( $$(date +%s) - start )) s"

# Board firmware (docs/firmware.md): `make firmware` compiles the app and SparkFun's driver with
# mpy-cross into build/firmware/image; `make flash PORT=/dev/ttyACM0 BOARD_ID=3` installs it and
# the board's config (MICROPYTHON=SEEED_XIAO_ESP32S3-...-v1.29.0.bin also writes MicroPython
# first, board in download mode); `make flash-all BOARD_MAP=boards.toml` does every attached board.
firmware: setup
	$(BIN)/python -m firmware.tools.build

flash: firmware
	$(BIN)/python -m firmware.tools.flash --port $(PORT) --board $(BOARD_ID) $(if $(MICROPYTHON),--micropython $(MICROPYTHON))

flash-all: firmware
	$(BIN)/python -m firmware.tools.flash --all --board-map $(BOARD_MAP)

clean:
	rm -rf build .pytest_cache

# The runtime as a systemd service (docs/runtime.md): unit, udev rules, the armor user, and
# /etc/armor/armor.toml (kept if present). Run as root on the robot. ARMOR_BIN is the armor
# executable the unit starts; it must be where the service can see it: not under /home, /root
# or /run/user (the unit has ProtectHome=yes) nor /tmp or /var/tmp (PrivateTmp=yes), so not this
# checkout's .venv. `make install-runtime` installs the runtime distribution (host/, armor-runtime:
# no training code) into $(ARMOR_PREFIX)/venv (ARMOR_EXTRAS=record on a Jetson, with
# VENV_FLAGS=--system-site-packages for NVIDIA's onnxruntime-gpu). ARMOR_PY (the python beside
# ARMOR_BIN; with DESTDIR the staged one when it is there) renders the unit's network policy.
# JETSON=1 adds the GPU drop-in. With DESTDIR the files are only staged there (packaging, tests).
ARMOR_PREFIX ?= /opt/armor
ARMOR_BIN ?= $(ARMOR_PREFIX)/venv/bin/armor
ARMOR_PY ?= $(dir $(ARMOR_BIN))python
ARMOR_EXTRAS ?= cpu,record
VENV_FLAGS ?=
DESTDIR ?=
UNIT_DIR ?= /etc/systemd/system
# The python that renders the network policy: the staged one when packaging (DESTDIR), as
# install-service's executable check does for ARMOR_BIN, else ARMOR_PY itself. Both are checked before
# anything is written, so a failure never leaves a half-written stage.
NETPOLICY_PY = $(if $(and $(DESTDIR),$(wildcard $(DESTDIR)$(ARMOR_PY))),$(DESTDIR)$(ARMOR_PY),$(ARMOR_PY))
install-runtime:
	$(PY) -m venv $(VENV_FLAGS) $(DESTDIR)$(ARMOR_PREFIX)/venv
	$(DESTDIR)$(ARMOR_PREFIX)/venv/bin/python -m pip install -q './host[$(ARMOR_EXTRAS)]'

install-service:
	@case "$(ARMOR_BIN)" in \
	  /home/*|/root/*|/run/user/*|/tmp/*|/var/tmp/*) echo "make install-service: ARMOR_BIN=$(ARMOR_BIN) is hidden from the service (ProtectHome=yes, PrivateTmp=yes); run 'make install-runtime' (a venv in $(ARMOR_PREFIX)) or give ARMOR_BIN=/opt/.../bin/armor" >&2; exit 2;; \
	  /*) ;; \
	  *) echo "make install-service: ARMOR_BIN=$(ARMOR_BIN) must be an absolute path" >&2; exit 2;; \
	esac
	@test -x "$(DESTDIR)$(ARMOR_BIN)" || test -x "$(ARMOR_BIN)" || { echo "make install-service: $(ARMOR_BIN) is not an executable; run 'make install-runtime' first (or give ARMOR_BIN)" >&2; exit 2; }
	@test -x "$(NETPOLICY_PY)" || { echo "make install-service: $(ARMOR_PY) (under DESTDIR or not) is not an executable; it renders the unit's network policy: run 'make install-runtime' first (or give ARMOR_PY)" >&2; exit 2; }
	install -d $(DESTDIR)$(UNIT_DIR) $(DESTDIR)/etc/armor $(DESTDIR)/etc/udev/rules.d $(DESTDIR)/usr/lib/sysusers.d
	sed 's|@ARMOR@|$(ARMOR_BIN)|g' deploy/armor.service.in > $(DESTDIR)$(UNIT_DIR)/armor.service
	chmod 0644 $(DESTDIR)$(UNIT_DIR)/armor.service
	test -e $(DESTDIR)/etc/armor/armor.toml || install -m 0644 deploy/armor.toml $(DESTDIR)/etc/armor/armor.toml
	install -d $(DESTDIR)$(UNIT_DIR)/armor.service.d
	$(NETPOLICY_PY) -m armor_runtime.service.netpolicy $(DESTDIR)/etc/armor/armor.toml > $(DESTDIR)$(UNIT_DIR)/armor.service.d/ip-address.conf
	if [ -n "$(JETSON)" ]; then install -D -m 0644 deploy/armor.service.d/jetson-gpu.conf \
	  $(DESTDIR)$(UNIT_DIR)/armor.service.d/jetson-gpu.conf; fi
	install -m 0644 deploy/70-armor.rules $(DESTDIR)/etc/udev/rules.d/70-armor.rules
	install -m 0644 deploy/armor.sysusers $(DESTDIR)/usr/lib/sysusers.d/armor.conf
	install -D -m 0644 docs/runtime.md $(DESTDIR)/usr/share/doc/armor/runtime.md
	if [ -z "$(DESTDIR)" ]; then systemd-sysusers && udevadm control --reload && \
	  udevadm trigger --subsystem-match=tty && systemctl daemon-reload && systemctl enable --now armor.service; fi
