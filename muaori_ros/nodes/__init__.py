"""Node shells: one module per node, each a class built as `Shell(runtime)` plus `main()`."""
