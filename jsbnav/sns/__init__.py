"""The satellite navigation system's side: the paper's error model and the receiver's fix.

- :mod:`.markov`: the Markov chains of the failure indicator (7) and the variance state (10);
- :mod:`.model`: the fault-aware error model (5)-(10), streaming and batch;
- :mod:`.channels`: the navigation parameters that carry an error model, and their units;
- :mod:`.receiver`: the truth plus the channels' errors, as one receiver fix;
- :mod:`.stage`: a run's receivers (every channel's model, every receiver's fix) as one stage of
  its pipeline, truth in, sample out, in the run's process or the table's helper.
"""
