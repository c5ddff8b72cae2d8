"""Trajectory tables (``traffic`` / OpenSky state vectors in Parquet, CSV or JSON lines): many
aircraft in one file -> flights -> the estimator's samples -> a Parquet dataset of estimates.

Modules (one job each): ``columns`` (the column convention and its units, ``--columns``),
``reading`` (files -> a normalised table), ``flights`` (a table -> flights by ``icao24`` and
gaps, with the counts of the rows dropped), ``samples`` (a flight's rows -> ``FixSample``,
``AltitudeSample``, ``VelocitySample``), ``output`` (estimates -> a DataFrame;
``FlightDataset``, the partitioned Parquet output and its summary), ``run`` (flights through
the replay's filter pass; the summary rows), ``cli`` (``shepf-replay TABLE``) and ``api``
(``shepf_ros.refine``).
"""
