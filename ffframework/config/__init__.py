"""The run-level configuration: where ``conf/`` lives, its typed schema, composing it.

:mod:`.compose` finds the packaged ``conf/`` folder, registers every structured config
in Hydra's ConfigStore (plug-in options and the run schema) and composes a primary
config outside a Hydra job (benchmarks, tests); :mod:`.run` is the typed schema of
``conf/run.yaml``.
"""
