<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-21T21:52:51.513042+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="motorway.nod.xml"/>
        <edge-files value="motorway.edg.xml"/>
        <connection-files value="motorway.con.xml"/>
    </input>

    <output>
        <output-file value="motorway.net.xml"/>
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

    <location netOffset="0.00,0.00" convBoundary="0.00,-80.00,4500.00,0.00" origBoundary="0.00,-80.00,4500.00,0.00" projParameter="!"/>

    <edge id=":B_0" function="internal">
        <lane id=":B_0_0" index="0" speed="27.77" length="3.21" shape="2926.51,-11.41 2927.46,-11.29 2928.11,-11.23 2928.76,-11.20 2929.71,-11.20"/>
    </edge>
    <edge id=":B_1" function="internal">
        <lane id=":B_1_0" index="0" speed="33.33" length="3.21" shape="2926.50,-8.00 2929.71,-8.00"/>
        <lane id=":B_1_1" index="1" speed="33.33" length="3.21" shape="2926.50,-4.80 2929.71,-4.80"/>
        <lane id=":B_1_2" index="2" speed="33.33" length="3.21" shape="2926.50,-1.60 2929.71,-1.60"/>
    </edge>
    <edge id=":C_0" function="internal">
        <lane id=":C_0_0" index="0" speed="33.33" length="8.00" shape="3296.00,-8.00 3304.00,-8.00"/>
        <lane id=":C_0_1" index="1" speed="33.33" length="8.00" shape="3296.00,-4.80 3304.00,-4.80"/>
        <lane id=":C_0_2" index="2" speed="33.33" length="8.00" shape="3296.00,-1.60 3304.00,-1.60"/>
    </edge>

    <edge id="A_B" from="A" to="B" priority="3">
        <lane id="A_B_0" index="0" speed="33.33" length="2926.50" shape="0.00,-8.00 2926.50,-8.00"/>
        <lane id="A_B_1" index="1" speed="33.33" length="2926.50" shape="0.00,-4.80 2926.50,-4.80"/>
        <lane id="A_B_2" index="2" speed="33.33" length="2926.50" shape="0.00,-1.60 2926.50,-1.60"/>
    </edge>
    <edge id="B_C" from="B" to="C" priority="3">
        <lane id="B_C_0" index="0" speed="33.33" length="366.29" acceleration="1" shape="2929.71,-11.20 3296.00,-11.20"/>
        <lane id="B_C_1" index="1" speed="33.33" length="366.29" shape="2929.71,-8.00 3296.00,-8.00"/>
        <lane id="B_C_2" index="2" speed="33.33" length="366.29" shape="2929.71,-4.80 3296.00,-4.80"/>
        <lane id="B_C_3" index="3" speed="33.33" length="366.29" shape="2929.71,-1.60 3296.00,-1.60"/>
    </edge>
    <edge id="C_D" from="C" to="D" priority="3">
        <lane id="C_D_0" index="0" speed="33.33" length="1196.00" shape="3304.00,-8.00 4500.00,-8.00"/>
        <lane id="C_D_1" index="1" speed="33.33" length="1196.00" shape="3304.00,-4.80 4500.00,-4.80"/>
        <lane id="C_D_2" index="2" speed="33.33" length="1196.00" shape="3304.00,-1.60 4500.00,-1.60"/>
    </edge>
    <edge id="R_B" from="R" to="B" priority="1">
        <lane id="R_B_0" index="0" speed="22.22" length="530.96" shape="2400.21,-81.59 2926.51,-11.41"/>
    </edge>

    <junction id="A" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-9.60"/>
    <junction id="B" type="priority" x="3000.00" y="0.00" incLanes="R_B_0 A_B_0 A_B_1 A_B_2" intLanes=":B_0_0 :B_1_0 :B_1_1 :B_1_2" shape="2929.71,0.00 2929.71,-12.80 2928.60,-12.81 2928.21,-12.82 2927.83,-12.86 2927.36,-12.91 2926.73,-13.00 2926.30,-9.83 2926.50,-9.60 2926.50,0.00">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0000" cont="0"/>
        <request index="2" response="0000" foes="0000" cont="0"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="C" type="priority" x="3300.00" y="0.00" incLanes="B_C_0 B_C_1 B_C_2 B_C_3" intLanes=":C_0_0 :C_0_1 :C_0_2" shape="3304.00,0.00 3304.00,-9.60 3300.97,-10.43 3299.03,-11.97 3297.79,-12.56 3296.00,-12.80 3296.00,0.00">
        <request index="0" response="000" foes="000" cont="0"/>
        <request index="1" response="000" foes="000" cont="0"/>
        <request index="2" response="000" foes="000" cont="0"/>
    </junction>
    <junction id="D" type="dead_end" x="4500.00" y="0.00" incLanes="C_D_0 C_D_1 C_D_2" intLanes="" shape="4500.00,-9.60 4500.00,0.00"/>
    <junction id="R" type="dead_end" x="2400.00" y="-80.00" incLanes="" intLanes="" shape="2400.00,-80.00 2400.42,-83.17"/>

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
