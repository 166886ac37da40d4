<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T11:25:53.749020+00:00 by Eclipse SUMO netconvert 1.28.0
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

    <location netOffset="0.00,0.00" convBoundary="0.00,-60.00,3000.00,0.00" origBoundary="0.00,-60.00,3000.00,0.00" projParameter="!"/>

    <edge id=":B_0" function="internal">
        <lane id=":B_0_0" index="0" speed="25.00" length="3.24" shape="1934.52,-11.44 1935.47,-11.30 1936.12,-11.23 1936.78,-11.20 1937.74,-11.20"/>
    </edge>
    <edge id=":B_1" function="internal">
        <lane id=":B_1_0" index="0" speed="27.78" length="3.24" shape="1934.50,-8.00 1937.74,-8.00"/>
        <lane id=":B_1_1" index="1" speed="27.78" length="3.24" shape="1934.50,-4.80 1937.74,-4.80"/>
        <lane id=":B_1_2" index="2" speed="27.78" length="3.24" shape="1934.50,-1.60 1937.74,-1.60"/>
    </edge>
    <edge id=":C_0" function="internal">
        <lane id=":C_0_0" index="0" speed="27.78" length="8.00" shape="2246.00,-8.00 2254.00,-8.00"/>
        <lane id=":C_0_1" index="1" speed="27.78" length="8.00" shape="2246.00,-4.80 2254.00,-4.80"/>
        <lane id=":C_0_2" index="2" speed="27.78" length="8.00" shape="2246.00,-1.60 2254.00,-1.60"/>
    </edge>

    <edge id="A_B" from="A" to="B" priority="3">
        <lane id="A_B_0" index="0" speed="27.78" length="1934.50" shape="0.00,-8.00 1934.50,-8.00"/>
        <lane id="A_B_1" index="1" speed="27.78" length="1934.50" shape="0.00,-4.80 1934.50,-4.80"/>
        <lane id="A_B_2" index="2" speed="27.78" length="1934.50" shape="0.00,-1.60 1934.50,-1.60"/>
    </edge>
    <edge id="B_C" from="B" to="C" priority="3">
        <lane id="B_C_0" index="0" speed="27.78" length="308.26" acceleration="1" shape="1937.74,-11.20 2246.00,-11.20"/>
        <lane id="B_C_1" index="1" speed="27.78" length="308.26" shape="1937.74,-8.00 2246.00,-8.00"/>
        <lane id="B_C_2" index="2" speed="27.78" length="308.26" shape="1937.74,-4.80 2246.00,-4.80"/>
        <lane id="B_C_3" index="3" speed="27.78" length="308.26" shape="1937.74,-1.60 2246.00,-1.60"/>
    </edge>
    <edge id="C_D" from="C" to="D" priority="3">
        <lane id="C_D_0" index="0" speed="27.78" length="746.00" shape="2254.00,-8.00 3000.00,-8.00"/>
        <lane id="C_D_1" index="1" speed="27.78" length="746.00" shape="2254.00,-4.80 3000.00,-4.80"/>
        <lane id="C_D_2" index="2" speed="27.78" length="746.00" shape="2254.00,-1.60 3000.00,-1.60"/>
    </edge>
    <edge id="R_B" from="R" to="B" priority="1">
        <lane id="R_B_0" index="0" speed="22.22" length="338.02" shape="1600.24,-61.58 1934.52,-11.44"/>
    </edge>

    <junction id="A" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-9.60"/>
    <junction id="B" type="priority" x="2000.00" y="0.00" incLanes="R_B_0 A_B_0 A_B_1 A_B_2" intLanes=":B_0_0 :B_1_0 :B_1_1 :B_1_2" shape="1937.74,0.00 1937.74,-12.80 1936.63,-12.81 1936.24,-12.83 1935.85,-12.87 1935.39,-12.93 1934.76,-13.02 1934.28,-9.86 1934.50,-9.60 1934.50,0.00">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0000" cont="0"/>
        <request index="2" response="0000" foes="0000" cont="0"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="C" type="priority" x="2250.00" y="0.00" incLanes="B_C_0 B_C_1 B_C_2 B_C_3" intLanes=":C_0_0 :C_0_1 :C_0_2" shape="2254.00,0.00 2254.00,-9.60 2250.97,-10.43 2249.03,-11.97 2247.79,-12.56 2246.00,-12.80 2246.00,0.00">
        <request index="0" response="000" foes="000" cont="0"/>
        <request index="1" response="000" foes="000" cont="0"/>
        <request index="2" response="000" foes="000" cont="0"/>
    </junction>
    <junction id="D" type="dead_end" x="3000.00" y="0.00" incLanes="C_D_0 C_D_1 C_D_2" intLanes="" shape="3000.00,-9.60 3000.00,0.00"/>
    <junction id="R" type="dead_end" x="1600.00" y="-60.00" incLanes="" intLanes="" shape="1600.00,-60.00 1600.47,-63.16"/>

    <connection from="A_B" to="B_C" fromLane="0" toLane="1" via=":B_1_0" dir="s" state="M"/>
    <connection from="A_B" to="B_C" fromLane="1" toLane="2" via=":B_1_1" dir="s" state="M"/>
    <connection from="A_B" to="B_C" fromLane="2" toLane="3" via=":B_1_2" dir="s" state="M"/>
    <connection from="B_C" to="C_D" fromLane="1" toLane="0" via=":C_0_0" dir="s" state="M"/>
    <connection from="B_C" to="C_D" fromLane="2" toLane="1" via=":C_0_1" dir="s" state="M"/>
    <connection from="B_C" to="C_D" fromLane="3" toLane="2" via=":C_0_2" dir="s" state="M"/>
    <connection from="R_B" to="B_C" fromLane="0" toLane="0" via=":B_0_0" dir="s" state="M"/>

    <connection from=":B_0" to="B_C" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":B_1" to="B_C" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":B_1" to="B_C" fromLane="1" toLane="2" dir="s" state="M"/>
    <connection from=":B_1" to="B_C" fromLane="2" toLane="3" dir="s" state="M"/>
    <connection from=":C_0" to="C_D" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_0" to="C_D" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":C_0" to="C_D" fromLane="2" toLane="2" dir="s" state="M"/>

</net>
