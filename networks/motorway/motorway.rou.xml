<?xml version="1.0" encoding="UTF-8"?>
<!-- written by atd3_sumo for scenario motorway, learned share 0.2, demand scale 1.0 -->
<routes>
    <vType id="learned" carFollowModel="IDM" accel="1.5" decel="3.0" emergencyDecel="9.0" tau="1.2" minGap="2.0" delta="4" length="4.5" maxSpeed="45" speedFactor="1" speedDev="0" color="1,0,0"/>
    <vType id="sumo" carFollowModel="IDM" accel="1.5" decel="3.0" emergencyDecel="9.0" tau="1.2" minGap="2.0" delta="4" length="4.5" maxSpeed="45" speedFactor="normc(1,0.1,0.2,2)" color="1,1,0"><param key="has.driverstate.device" value="true"/></vType>
    <vTypeDistribution id="mixed" vTypes="learned sumo" probabilities="0.2 0.8"/>
    <route id="main" edges="A_B B_C C_D"/>
    <route id="ramp" edges="R_B B_C C_D"/>
    <flow id="main" type="mixed" route="main" begin="0" end="86400.0" vehsPerHour="4800.0" departLane="free" departSpeed="max"/>
    <flow id="ramp" type="mixed" route="ramp" begin="0" end="86400.0" vehsPerHour="1000.0" departLane="0" departSpeed="max"/>
</routes>
