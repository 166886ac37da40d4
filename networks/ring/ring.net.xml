<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T11:22:53.615871+00:00 by Eclipse SUMO netconvert 1.28.0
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

    <location netOffset="0.00,0.00" convBoundary="-41.40,-41.40,41.40,41.40" origBoundary="-41.40,-41.40,41.40,41.40" projParameter="!"/>

    <edge id=":E_0" function="internal">
        <lane id=":E_0_0" index="0" speed="30.00" length="0.21" shape="43.00,-0.10 43.00,-0.04 43.00,0.00 43.00,0.04 43.00,0.10"/>
    </edge>
    <edge id=":W_0" function="internal">
        <lane id=":W_0_0" index="0" speed="30.00" length="0.21" shape="-43.00,0.10 -43.00,0.04 -43.00,-0.00 -43.00,-0.04 -43.00,-0.10"/>
    </edge>

    <edge id="bottom" from="W" to="E" priority="-1" shape="-41.40,0.00 -41.05,-5.40 -39.99,-10.72 -38.25,-15.84 -35.85,-20.70 -32.84,-25.20 -29.27,-29.27 -25.20,-32.84 -20.70,-35.85 -15.84,-38.25 -10.72,-39.99 -5.40,-41.05 0.00,-41.40 5.40,-41.05 10.72,-39.99 15.84,-38.25 20.70,-35.85 25.20,-32.84 29.27,-29.27 32.84,-25.20 35.85,-20.70 38.25,-15.84 39.99,-10.72 41.05,-5.40 41.40,0.00">
        <lane id="bottom_0" index="0" speed="30.00" length="134.79" shape="-43.00,-0.10 -42.64,-5.61 -41.54,-11.14 -39.73,-16.45 -37.24,-21.50 -34.11,-26.18 -30.40,-30.40 -26.18,-34.11 -21.50,-37.24 -16.45,-39.73 -11.14,-41.54 -5.61,-42.64 0.00,-43.00 5.61,-42.64 11.14,-41.54 16.45,-39.73 21.50,-37.24 26.18,-34.11 30.40,-30.40 34.11,-26.18 37.24,-21.50 39.73,-16.45 41.54,-11.14 42.64,-5.61 43.00,-0.10"/>
    </edge>
    <edge id="top" from="E" to="W" priority="-1" shape="41.40,0.00 41.05,5.40 39.99,10.72 38.25,15.84 35.85,20.70 32.84,25.20 29.27,29.27 25.20,32.84 20.70,35.85 15.84,38.25 10.72,39.99 5.40,41.05 0.00,41.40 -5.40,41.05 -10.72,39.99 -15.84,38.25 -20.70,35.85 -25.20,32.84 -29.27,29.27 -32.84,25.20 -35.85,20.70 -38.25,15.84 -39.99,10.72 -41.05,5.40 -41.40,0.00">
        <lane id="top_0" index="0" speed="30.00" length="134.79" shape="43.00,0.10 42.64,5.61 41.54,11.14 39.73,16.45 37.24,21.50 34.11,26.18 30.40,30.40 26.18,34.11 21.50,37.24 16.45,39.73 11.14,41.54 5.61,42.64 0.00,43.00 -5.61,42.64 -11.14,41.54 -16.45,39.73 -21.50,37.24 -26.18,34.11 -30.40,30.40 -34.11,26.18 -37.24,21.50 -39.73,16.45 -41.54,11.14 -42.64,5.61 -43.00,0.10"/>
    </edge>

    <junction id="E" type="priority" x="41.40" y="0.00" incLanes="bottom_0" intLanes=":E_0_0" shape="44.59,-0.21 41.40,0.00 44.59,0.21 44.60,0.05 44.60,0.00 44.60,-0.12">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="W" type="priority" x="-41.40" y="0.00" incLanes="top_0" intLanes=":W_0_0" shape="-44.59,0.21 -41.40,-0.00 -44.59,-0.21 -44.60,-0.05 -44.60,-0.00 -44.60,0.12">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>

    <connection from="bottom" to="top" fromLane="0" toLane="0" via=":E_0_0" dir="s" state="M"/>
    <connection from="top" to="bottom" fromLane="0" toLane="0" via=":W_0_0" dir="s" state="M"/>

    <connection from=":E_0" to="top" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":W_0" to="bottom" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
