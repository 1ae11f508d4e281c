"""The run folder's records: the samples table, the summary, the plot.

- :mod:`.rowformat`: the table's columns, and the helper process that formats packed rows;
- :mod:`.table`: the samples table's writer (an output of the run) and reader;
- :mod:`.summary`: the summary's JSON and the ground truth's counts (an output of the run);
- :mod:`.plot`: the ground-speed plot.
"""
