"""The node table: parameter files, graphs, launch files, compose (see .graphs)."""
