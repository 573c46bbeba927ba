"""Tools over recorded runs: analysis (figures of merit), plots and export of CAN frames."""
