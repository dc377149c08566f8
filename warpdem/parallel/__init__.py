"""Domain decomposition over MPI ranks: ownership, halo (ghosts), migration, exact sums."""
