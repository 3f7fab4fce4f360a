"""The package's version, in a module of its own: the run layer (``runs.rundir``) and the
command line read it without importing the package's entry points (``stratagem``)."""

__version__ = "0.1.0"
