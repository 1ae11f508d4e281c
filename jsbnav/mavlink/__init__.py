"""MAVLink out and in: pure encoding, the transports, the telemetry log, and what goes out when.

- :mod:`.encode`: MAVLink 2 messages from fixes, ground truth and sensor readings (units converted here);
- :mod:`.link`: pymavlink's connection strings as non-blocking links;
- :mod:`.tlog`: the ``.tlog`` writer;
- :mod:`.stream`: the profiles, their rates, and the per-sample streamer of a run.
"""
