"""Reports: error against run time, and stability on stiff and extreme cases."""
