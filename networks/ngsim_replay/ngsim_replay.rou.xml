<?xml version="1.0" encoding="UTF-8"?>
<!-- written by atd3_sumo for scenario ngsim_replay, learned share 1.0, demand scale 1.0 -->
<routes>
    <vType id="learned" carFollowModel="IDM" accel="3.5" decel="7.5" emergencyDecel="9.0" tau="1.0" minGap="2.0" length="4.5" maxSpeed="40" color="1,0,0"/>
    <vType id="sumo" carFollowModel="IDM" accel="3.5" decel="7.5" emergencyDecel="9.0" tau="1.0" minGap="2.0" length="4.5" maxSpeed="40" color="0,0,1"></vType>
    <vTypeDistribution id="mixed" vTypes="learned" probabilities="1.0"/>
    <route id="road" edges="road"/>
</routes>
