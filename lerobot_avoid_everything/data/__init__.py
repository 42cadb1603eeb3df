"""LeRobotDataset files of the data contract: `writer` writes expert trajectories as a LeRobotDataset v3
(the dataset builders, DAgger's relabelled rounds), `frames` reads every frame back as numpy arrays."""
