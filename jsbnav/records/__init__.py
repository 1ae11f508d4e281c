"""The run folder's records: the samples table, the summary, the plots.

- :mod:`.rowformat`: the table's columns, and the helper process that formats packed rows;
- :mod:`.table`: the samples table's writer (an output of the run), and ``read_samples`` (lists);
- :mod:`.reading`: the table read back in blocks of numpy columns, in bounded memory;
- :mod:`.summary`: the summary's JSON and the ground truth's counts (an output of the run);
- :mod:`.decimate`: what a plot can show of a long table (per-bucket envelopes, spans);
- :mod:`.plot`: the ground-speed plot and the track plot.
"""
