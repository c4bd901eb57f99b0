"""One module per ``vdrive-eval`` command; each is a thin wrapper over a library function."""
