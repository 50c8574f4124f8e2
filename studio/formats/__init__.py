"""Every file format the studio reads or writes, one module per kind."""
