"""The findings: what evoloco's runs say about chapter 3 of the thesis and Teo & Abbass 2004,
read from run directories (never simulated here; evoloco.replay simulates, evoloco.report writes
what it gives).

    runs        the one run model (Run), loaded from a run directory or a report's results,
                with its setup and versions checked; the replays of its best genomes
    metrics     what a run measures (front sizes, controllers delivered, evaluations spent,
                collapses), once, for the claims and for a report's tables (evoloco.tables)
    statistics  the paired tests, intervals, Holm's correction and the verdict words
    claims      every claim once, as data: its source, its test, and the function that judges it
    setup       where a run's setup departs from the thesis's (the by-design table)
    page        the two renderings of the claims: `evoloco reproduce`'s page and the section of
                a report's comparisons.md
    sweep       `evoloco report SWEEP_DIR`: one table and one plot across a sweep's points
"""
