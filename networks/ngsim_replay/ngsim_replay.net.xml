<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T11:22:53.519560+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="ngsim_replay.nod.xml"/>
        <edge-files value="ngsim_replay.edg.xml"/>
    </input>

    <output>
        <output-file value="ngsim_replay.net.xml"/>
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

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,3000.00,0.00" origBoundary="0.00,0.00,3000.00,0.00" projParameter="!"/>

    <edge id="road" from="S" to="E" priority="-1">
        <lane id="road_0" index="0" speed="40.00" length="3000.00" shape="0.00,-1.60 3000.00,-1.60"/>
    </edge>

    <junction id="E" type="dead_end" x="3000.00" y="0.00" incLanes="road_0" intLanes="" shape="3000.00,-3.20 3000.00,0.00"/>
    <junction id="S" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-3.20"/>

</net>
