<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-14T00:47:38.523956+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="ring.nod.xml"/>
        <edge-files value="ring.edg.xml"/>
    </input>

    <output>
        <output-file value="ring.net.xml"/>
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

    <location netOffset="0.00,0.00" convBoundary="-35.04,-35.04,35.04,35.04" origBoundary="-35.04,-35.04,35.04,35.04" projParameter="!"/>

    <edge id=":E_0" function="internal">
        <lane id=":E_0_0" index="0" speed="30.00" length="0.21" shape="36.64,-0.10 36.64,-0.04 36.64,0.00 36.64,0.04 36.64,0.10"/>
    </edge>
    <edge id=":W_0" function="internal">
        <lane id=":W_0_0" index="0" speed="30.00" length="0.21" shape="-36.64,0.10 -36.64,0.04 -36.64,-0.00 -36.64,-0.04 -36.64,-0.10"/>
    </edge>

    <edge id="bottom" from="W" to="E" priority="-1" shape="-35.04,0.00 -34.74,-4.57 -33.84,-9.07 -32.37,-13.41 -30.34,-17.52 -27.80,-21.33 -24.78,-24.78 -21.33,-27.80 -17.52,-30.34 -13.41,-32.37 -9.07,-33.84 -4.57,-34.74 0.00,-35.04 4.57,-34.74 9.07,-33.84 13.41,-32.37 17.52,-30.34 21.33,-27.80 24.78,-24.78 27.80,-21.33 30.34,-17.52 32.37,-13.41 33.84,-9.07 34.74,-4.57 35.04,0.00">
        <lane id="bottom_0" index="0" speed="30.00" length="114.82" shape="-36.64,-0.10 -36.33,-4.78 -35.39,-9.49 -33.85,-14.02 -31.73,-18.32 -29.07,-22.30 -25.91,-25.91 -22.30,-29.07 -18.32,-31.73 -14.02,-33.85 -9.49,-35.39 -4.78,-36.33 0.00,-36.64 4.78,-36.33 9.49,-35.39 14.02,-33.85 18.32,-31.73 22.30,-29.07 25.91,-25.91 29.07,-22.30 31.73,-18.32 33.85,-14.02 35.39,-9.49 36.33,-4.78 36.64,-0.10"/>
    </edge>
    <edge id="top" from="E" to="W" priority="-1" shape="35.04,0.00 34.74,4.57 33.84,9.07 32.37,13.41 30.34,17.52 27.80,21.33 24.78,24.78 21.33,27.80 17.52,30.34 13.41,32.37 9.07,33.84 4.57,34.74 0.00,35.04 -4.57,34.74 -9.07,33.84 -13.41,32.37 -17.52,30.34 -21.33,27.80 -24.78,24.78 -27.80,21.33 -30.34,17.52 -32.37,13.41 -33.84,9.07 -34.74,4.57 -35.04,0.00">
        <lane id="top_0" index="0" speed="30.00" length="114.82" shape="36.64,0.10 36.33,4.78 35.39,9.49 33.85,14.02 31.73,18.32 29.07,22.30 25.91,25.91 22.30,29.07 18.32,31.73 14.02,33.85 9.49,35.39 4.78,36.33 0.00,36.64 -4.78,36.33 -9.49,35.39 -14.02,33.85 -18.32,31.73 -22.30,29.07 -25.91,25.91 -29.07,22.30 -31.73,18.32 -33.85,14.02 -35.39,9.49 -36.33,4.78 -36.64,0.10"/>
    </edge>

    <junction id="E" type="priority" x="35.04" y="0.00" incLanes="bottom_0" intLanes=":E_0_0" shape="38.23,-0.21 35.04,0.00 38.23,0.21 38.24,0.05 38.24,0.00 38.24,-0.12">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="W" type="priority" x="-35.04" y="0.00" incLanes="top_0" intLanes=":W_0_0" shape="-38.23,0.21 -35.04,-0.00 -38.23,-0.21 -38.24,-0.05 -38.24,-0.00 -38.24,0.12">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>

    <connection from="bottom" to="top" fromLane="0" toLane="0" via=":E_0_0" dir="s" state="M"/>
    <connection from="top" to="bottom" fromLane="0" toLane="0" via=":W_0_0" dir="s" state="M"/>

    <connection from=":E_0" to="top" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":W_0" to="bottom" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
