# Write no .rrd recordings.
enabled: false
