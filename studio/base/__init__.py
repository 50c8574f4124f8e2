"""The base layer: errors, data paths, atomic writes, the output-folder rule,
the versioned data-file reader, the argument checks and the shared constants.
Imports nothing else of the studio."""
