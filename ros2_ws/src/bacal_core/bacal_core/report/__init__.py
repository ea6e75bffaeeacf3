"""The calibration report: content, figures and HTML/Markdown rendering."""
