# A dense float32 array with its shape, row-major (C order).
# Batches travel as one flat array, never as nested messages per item (docs/design.md "Graph").
# Example: a trajectory batch has shape [N, 7, 79] and N*553 values, joint-major per item.
uint32[] shape
float32[] data
