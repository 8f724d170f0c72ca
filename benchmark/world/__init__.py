"""The world kernel: the rules of the Smart Help world as pure, jit/vmap-able JAX functions."""
