"""Closed-loop replay of NGSIM: the batched replay every trainer and evaluation drives, and
the gymnasium environments over it.

Importing this package registers :data:`~atd3_sumo.envs.registration.ENV_ID` with gymnasium
(``import atd3_sumo`` alone imports neither gymnasium nor torch).
"""

from atd3_sumo.envs.registration import register_envs as _register_envs

_register_envs()
