# The two commands of the README: `make demo` and `make test`. Both set up a fresh machine.

OUT ?= out/demo

.PHONY: setup demo test bench pipeline

setup:
	tools/setup.sh

demo: setup
	cargo run --release -- demo --out $(OUT)

test: setup
	cargo test

bench: setup
	cargo run --release -- bench --baseline numpy

# The full pipeline on rendered imagery: synth → embed (descriptor model) → simulate.
PIPE ?= out/pipeline
pipeline: setup
	cargo build --release
	target/release/reefscout synth --site sparse --out $(PIPE)/site
	target/release/reefscout embed --model assets/descriptor.onnx --images $(PIPE)/site/images --out $(PIPE)/site/embeddings.safetensors
	target/release/reefscout site check $(PIPE)/site
	for s in gorgonia orbicella antillogorgia; do target/release/reefscout simulate --site $(PIPE)/site --species $$s --out $(PIPE)/$$s || exit 1; done
