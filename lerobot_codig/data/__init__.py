"""Data tools: motion-only datasets and scripted demonstrations, written as LeRobotDatasets."""
