"""atd3-sumo: learn car-following drivers from NGSIM (ATD3) and drive SUMO with them.

Data flows one way: ``data`` (NGSIM -> canonical SI episodes) -> ``envs`` (closed-loop
replay) -> ``models`` / ``training`` -> ``policy_file`` -> ``evaluation`` -> ``sumo``.
Everything inside is SI: metres, m/s, m/s², seconds.
"""

__version__ = "0.1.0"
