"""What a run leaves behind and shows: the record and results.json (`record`, `results`), the trace
file (`tracefile`), the Rerun recording run.rrd (`rrd`), the report's figures (`figures`), the summary
printed at the end (`summary`), the live view (`live_view`) and the progress bar (`progress`)."""
