"""GPS: broadcast ephemeris, receiver-satellite geometry, Doppler velocity, the Doppler checked against the
orbits, and single-point position."""
