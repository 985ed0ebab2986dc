"""Signal processing of rotor_twin: order amplitudes, spectra, indicators. numpy/scipy only."""
