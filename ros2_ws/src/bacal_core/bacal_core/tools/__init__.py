"""Command-line tools: replay, report and design (bacal-replay, bacal-report, bacal-design)."""
