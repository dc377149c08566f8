"""Result files: HDF5 series and final state, CSV curves, plots, VTU frames."""
