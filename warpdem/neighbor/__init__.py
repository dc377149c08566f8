"""Cell binning and Verlet neighbour lists with pid-keyed contact history."""
