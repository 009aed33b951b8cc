"""The batch wing: ``hoe-batch``, hoe-infer over many recordings on Ray (docs/batch.md).

inputs.py (which recordings, and the names of their outputs), options.py (the command line, hoe-infer's options
borrowed, the options' hash), manifest.py (what is done), task.py (one recording on a worker), schedule.py (the
Ray tasks and their retries), report.py (progress line and closing table), cli.py (the command).
Ray is imported only by schedule.py and task.py, and only when a batch runs (the optional extra [batch]).

Exports to the other wings: none; it is a command above them (its entry point is runtime.batch.cli:main).
"""
