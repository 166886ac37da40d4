<?xml version="1.0" encoding="UTF-8"?>
<!-- written by atd3_sumo for scenario ring, learned share 0.5 -->
<routes>
    <vType id="learned" carFollowModel="IDM" accel="1.0" decel="1.5" emergencyDecel="9.0" tau="1.5" minGap="2.0" delta="4" length="4.5" maxSpeed="30" color="1,0,0"/>
    <vType id="sumo" carFollowModel="IDM" accel="1.0" decel="1.5" emergencyDecel="9.0" tau="1.5" minGap="2.0" delta="4" length="4.5" maxSpeed="30" color="1,1,0"></vType>
    <vTypeDistribution id="mixed" vTypes="learned sumo" probabilities="0.5 0.5"/>
    <route id="ring" edges="top bottom" repeat="1000"/>
    <vehicle id="init0.0" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="129.074" departSpeed="0"/>
    <vehicle id="init0.1" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="116.801" departSpeed="0"/>
    <vehicle id="init0.2" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="104.528" departSpeed="0"/>
    <vehicle id="init0.3" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="92.255" departSpeed="0"/>
    <vehicle id="init0.4" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="79.983" departSpeed="0"/>
    <vehicle id="init0.5" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="67.710" departSpeed="0"/>
    <vehicle id="init0.6" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="55.437" departSpeed="0"/>
    <vehicle id="init0.7" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="43.165" departSpeed="0"/>
    <vehicle id="init0.8" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="30.892" departSpeed="0"/>
    <vehicle id="init0.9" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="18.619" departSpeed="0"/>
    <vehicle id="init0.10" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="6.346" departSpeed="0"/>
    <vehicle id="init0.11" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="128.864" departSpeed="0"/>
    <vehicle id="init0.12" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="116.591" departSpeed="0"/>
    <vehicle id="init0.13" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="104.318" departSpeed="0"/>
    <vehicle id="init0.14" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="92.045" departSpeed="0"/>
    <vehicle id="init0.15" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="79.773" departSpeed="0"/>
    <vehicle id="init0.16" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="67.500" departSpeed="0"/>
    <vehicle id="init0.17" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="55.227" departSpeed="0"/>
    <vehicle id="init0.18" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="42.955" departSpeed="0"/>
    <vehicle id="init0.19" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="30.682" departSpeed="0"/>
    <vehicle id="init0.20" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="18.409" departSpeed="0"/>
    <vehicle id="init0.21" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="6.136" departSpeed="0"/>
</routes>
