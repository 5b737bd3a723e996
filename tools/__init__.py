"""Developer tools of the checkout (not shipped in the wheel): benchmarks and fuzz targets."""
