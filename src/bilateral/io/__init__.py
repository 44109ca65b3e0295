"""Files: atomic run folders and the writers of records and summaries."""
