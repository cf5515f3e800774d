"""Success rates over many simulated runs: randomised junction trials (``trials``), deliveries
between a map's stations (``delivery``), and the process pool that runs either (``pool``)."""
