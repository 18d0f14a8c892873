"""Files in and out: the result file, atomic writes, exporters and readers of foreign outputs."""
