"""Reading and writing mission bundles and run outputs (layer L4)."""
