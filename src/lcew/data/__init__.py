"""Data layer: readers and writers of INTERACTION trackfiles and lanelet2 maps, road frame,
LC events, ROI, samples."""
