"""Helper processes beside a run: rendering, the overlay video, the figure."""
