<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-14T01:37:29.368104+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="highway.nod.xml"/>
        <edge-files value="highway.edg.xml"/>
        <connection-files value="highway.con.xml"/>
    </input>

    <output>
        <output-file value="highway.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,-60.00,1800.00,0.00" origBoundary="0.00,-60.00,1800.00,0.00" projParameter="!"/>

    <edge id=":B_0" function="internal">
        <lane id=":B_0_0" index="0" speed="11.11" length="3.31" shape="1016.53,-8.33 1017.50,-8.14 1018.16,-8.04 1018.83,-8.01 1019.82,-8.00"/>
    </edge>
    <edge id=":B_1" function="internal">
        <lane id=":B_1_0" index="0" speed="13.89" length="3.32" shape="1016.50,-4.80 1019.82,-4.80"/>
        <lane id=":B_1_1" index="1" speed="13.89" length="3.32" shape="1016.50,-1.60 1019.82,-1.60"/>
    </edge>
    <edge id=":C_0" function="internal">
        <lane id=":C_0_0" index="0" speed="13.89" length="8.00" shape="1296.00,-4.80 1304.00,-4.80"/>
        <lane id=":C_0_1" index="1" speed="13.89" length="8.00" shape="1296.00,-1.60 1304.00,-1.60"/>
    </edge>

    <edge id="A_B" from="A" to="B" priority="3">
        <lane id="A_B_0" index="0" speed="13.89" length="1016.50" shape="0.00,-4.80 1016.50,-4.80"/>
        <lane id="A_B_1" index="1" speed="13.89" length="1016.50" shape="0.00,-1.60 1016.50,-1.60"/>
    </edge>
    <edge id="B_C" from="B" to="C" priority="3">
        <lane id="B_C_0" index="0" speed="13.89" length="276.18" shape="1019.82,-8.00 1296.00,-8.00"/>
        <lane id="B_C_1" index="1" speed="13.89" length="276.18" shape="1019.82,-4.80 1296.00,-4.80"/>
        <lane id="B_C_2" index="2" speed="13.89" length="276.18" shape="1019.82,-1.60 1296.00,-1.60"/>
    </edge>
    <edge id="C_D" from="C" to="D" priority="3">
        <lane id="C_D_0" index="0" speed="13.89" length="496.00" shape="1304.00,-4.80 1800.00,-4.80"/>
        <lane id="C_D_1" index="1" speed="13.89" length="496.00" shape="1304.00,-1.60 1800.00,-1.60"/>
    </edge>
    <edge id="R_B" from="R" to="B" priority="1">
        <lane id="R_B_0" index="0" speed="8.33" length="271.49" shape="750.31,-61.57 1016.53,-8.33"/>
    </edge>

    <junction id="A" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-6.40"/>
    <junction id="B" type="priority" x="1050.00" y="0.00" incLanes="R_B_0 A_B_0 A_B_1" intLanes=":B_0_0 :B_1_0 :B_1_1" shape="1019.82,0.00 1019.82,-9.60 1018.71,-9.61 1018.32,-9.64 1017.94,-9.69 1017.47,-9.77 1016.85,-9.89 1016.22,-6.76 1016.50,-6.40 1016.50,0.00">
        <request index="0" response="000" foes="000" cont="0"/>
        <request index="1" response="000" foes="000" cont="0"/>
        <request index="2" response="000" foes="000" cont="0"/>
    </junction>
    <junction id="C" type="priority" x="1300.00" y="0.00" incLanes="B_C_0 B_C_1 B_C_2" intLanes=":C_0_0 :C_0_1" shape="1304.00,0.00 1304.00,-6.40 1300.97,-7.23 1299.03,-8.77 1297.79,-9.36 1296.00,-9.60 1296.00,0.00">
        <request index="0" response="00" foes="00" cont="0"/>
        <request index="1" response="00" foes="00" cont="0"/>
    </junction>
    <junction id="D" type="dead_end" x="1800.00" y="0.00" incLanes="C_D_0 C_D_1" intLanes="" shape="1800.00,-6.40 1800.00,0.00"/>
    <junction id="R" type="dead_end" x="750.00" y="-60.00" incLanes="" intLanes="" shape="750.00,-60.00 750.63,-63.14"/>

    <connection from="A_B" to="B_C" fromLane="0" toLane="1" via=":B_1_0" dir="s" state="M"/>
    <connection from="A_B" to="B_C" fromLane="1" toLane="2" via=":B_1_1" dir="s" state="M"/>
    <connection from="B_C" to="C_D" fromLane="1" toLane="0" via=":C_0_0" dir="s" state="M"/>
    <connection from="B_C" to="C_D" fromLane="2" toLane="1" via=":C_0_1" dir="s" state="M"/>
    <connection from="R_B" to="B_C" fromLane="0" toLane="0" via=":B_0_0" dir="s" state="M"/>

    <connection from=":B_0" to="B_C" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":B_1" to="B_C" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":B_1" to="B_C" fromLane="1" toLane="2" dir="s" state="M"/>
    <connection from=":C_0" to="C_D" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_0" to="C_D" fromLane="1" toLane="1" dir="s" state="M"/>

</net>
