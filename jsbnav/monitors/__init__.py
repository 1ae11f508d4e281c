"""Integrity monitors of the receiver, and scoring any monitor's alarms against the ground truth.

- :mod:`.detectors`: whitening, chi2, CUSUM and the model-matched GPB2 detector;
- :mod:`.monitoring`: the monitors on a run folder (offline) and on a MAVLink link (online);
- :mod:`.score`: failure episodes from the ground truth, alarms from files or telemetry, the figures.
"""
