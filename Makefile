# The two commands of the README. Each installs what it needs first (idempotent), then runs.
INSTRUCTION ?= pick up the screwdriver and place it on the tray

.PHONY: demo test lint bench

demo:
	@bash scripts/setup.sh
	HF_HUB_OFFLINE=1 .venv/bin/arrc run "$(INSTRUCTION)"

test:
	@bash scripts/setup.sh --dev
	.venv/bin/ruff check .
	HF_HUB_OFFLINE=1 .venv/bin/python -m pytest -q -n 2 --dist loadfile -m "not realtime"
	HF_HUB_OFFLINE=1 .venv/bin/python -m pytest -q -m realtime

bench:
	@bash scripts/setup.sh --dev
	HF_HUB_OFFLINE=1 .venv/bin/python bench/report.py $(if $(FULL),--full,)
