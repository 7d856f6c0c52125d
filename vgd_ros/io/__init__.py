"""Everything that touches files: the message typestore, bag reading and writing, importers."""
