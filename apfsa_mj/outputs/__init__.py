"""What a run leaves on disk: the run folder, the Rerun recording, video, images and figures."""
