"""Experiments over many runs: ``swarmcity sweep`` (:mod:`.plan` the sweep file and its runs,
:mod:`.sweep` their execution, :mod:`.results` the tables) and ``swarmcity tune`` (:mod:`.genes`,
:mod:`.evaluate`, :mod:`.tune`), on this machine's cores or a Dask cluster (:mod:`.executors`),
one fresh process per run (:mod:`.process`)."""
