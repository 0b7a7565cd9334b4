"""The pipeline: the stages in order, batch builds, the output folder."""
