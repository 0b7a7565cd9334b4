"""The model: design files into an immutable `Linkage`, and its `Plan`."""
