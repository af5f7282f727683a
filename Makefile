# The two commands of the README: `make demo` and `make test`. Both set up a fresh machine.

OUT ?= out/demo

.PHONY: setup demo test bench

setup:
	tools/setup.sh

demo: setup
	cargo run --release -- demo --out $(OUT)

test: setup
	cargo test

bench: setup
	cargo run --release -- bench --baseline numpy
