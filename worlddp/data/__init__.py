"""Play data: state-only collection, the render pass, on-disk TorchRL buffers and samplers."""
