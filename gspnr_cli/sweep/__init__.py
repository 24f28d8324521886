"""Parameter studies (``gspnr sweep``, docs/sweep.md): :mod:`~gspnr_cli.sweep.study` (the study
model, the grid, the parameter changes), :mod:`~gspnr_cli.sweep.cells` (preparing and running one
cell), :mod:`~gspnr_cli.sweep.runner` (local processes or a Dask cluster; the results files)."""

__all__: list[str] = []  # the package re-exports nothing: import its modules
