"""Runs a configured virtual RTHS: run configurations, the rths command line, the recorder
node, the offline backend and reports."""
