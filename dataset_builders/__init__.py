"""Command-line dataset builders: expert demonstrations and reference-data conversion into LeRobotDataset v3.

The generator and converter land with the expert-data issue; this package exists so the distribution's layout
is fixed from the start.
"""
