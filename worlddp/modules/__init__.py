"""Models, each a TensorDictModule: frozen backbones, the object-centric encoder, and their losses."""
