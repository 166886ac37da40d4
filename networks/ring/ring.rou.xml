<?xml version="1.0" encoding="UTF-8"?>
<!-- written by atd3_sumo for scenario ring, learned share 0.5, demand scale 1.0 -->
<routes>
    <vType id="learned" carFollowModel="IDM" accel="1.0" decel="1.5" emergencyDecel="9.0" tau="1.5" minGap="2.0" delta="4" length="4.5" maxSpeed="30" color="1,0,0"/>
    <vType id="sumo" carFollowModel="IDM" accel="1.0" decel="1.5" emergencyDecel="9.0" tau="1.5" minGap="2.0" delta="4" length="4.5" maxSpeed="30" color="1,1,0"></vType>
    <vTypeDistribution id="mixed" vTypes="learned sumo" probabilities="0.5 0.5"/>
    <route id="ring" edges="top bottom" repeat="1000"/>
    <vehicle id="init0.0" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="80.635" departSpeed="0"/>
    <vehicle id="init0.1" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="71.544" departSpeed="0"/>
    <vehicle id="init0.2" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="62.453" departSpeed="0"/>
    <vehicle id="init0.3" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="53.362" departSpeed="0"/>
    <vehicle id="init0.4" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="44.271" departSpeed="0"/>
    <vehicle id="init0.5" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="35.180" departSpeed="0"/>
    <vehicle id="init0.6" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="26.089" departSpeed="0"/>
    <vehicle id="init0.7" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="16.998" departSpeed="0"/>
    <vehicle id="init0.8" type="mixed" route="ring" depart="0" departEdge="1" departLane="0" departPos="7.907" departSpeed="0"/>
    <vehicle id="init0.9" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="113.636" departSpeed="0"/>
    <vehicle id="init0.10" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="104.545" departSpeed="0"/>
    <vehicle id="init0.11" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="95.455" departSpeed="0"/>
    <vehicle id="init0.12" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="86.364" departSpeed="0"/>
    <vehicle id="init0.13" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="77.273" departSpeed="0"/>
    <vehicle id="init0.14" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="68.182" departSpeed="0"/>
    <vehicle id="init0.15" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="59.091" departSpeed="0"/>
    <vehicle id="init0.16" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="50.000" departSpeed="0"/>
    <vehicle id="init0.17" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="40.909" departSpeed="0"/>
    <vehicle id="init0.18" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="31.818" departSpeed="0"/>
    <vehicle id="init0.19" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="22.727" departSpeed="0"/>
    <vehicle id="init0.20" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="13.636" departSpeed="0"/>
    <vehicle id="init0.21" type="mixed" route="ring" depart="0" departEdge="0" departLane="0" departPos="4.545" departSpeed="0"/>
</routes>
