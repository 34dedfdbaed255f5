<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-17T23:27:15.275217+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="road.nod.xml"/>
        <edge-files value="road.edg.xml"/>
    </input>

    <output>
        <output-file value="road.net.xml"/>
        <output.street-names value="false"/>
    </output>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

    <report>
        <no-warnings value="true"/>
    </report>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,4600.00,0.00" origBoundary="0.00,0.00,4600.00,0.00" projParameter="!"/>

    <edge id=":n1_0" function="internal">
        <lane id=":n1_0_0" index="0" speed="20.85" length="0.10" shape="1200.00,-1.60 1200.00,-1.60"/>
    </edge>
    <edge id=":n2_0" function="internal">
        <lane id=":n2_0_0" index="0" speed="23.35" length="0.10" shape="2200.00,-1.60 2200.00,-1.60"/>
    </edge>
    <edge id=":n3_0" function="internal">
        <lane id=":n3_0_0" index="0" speed="26.00" length="0.10" shape="3400.00,-1.60 3400.00,-1.60"/>
    </edge>

    <edge id="e1" from="n0" to="n1" priority="-1">
        <lane id="e1_0" index="0" speed="25.00" length="1200.00" shape="0.00,-1.60 1200.00,-1.60"/>
    </edge>
    <edge id="e2" from="n1" to="n2" priority="-1">
        <lane id="e2_0" index="0" speed="16.70" length="1000.00" shape="1200.00,-1.60 2200.00,-1.60"/>
    </edge>
    <edge id="e3" from="n2" to="n3" priority="-1">
        <lane id="e3_0" index="0" speed="30.00" length="1200.00" shape="2200.00,-1.60 3400.00,-1.60"/>
    </edge>
    <edge id="e4" from="n3" to="n4" priority="-1">
        <lane id="e4_0" index="0" speed="22.00" length="1200.00" shape="3400.00,-1.60 4600.00,-1.60"/>
    </edge>

    <junction id="n0" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-3.20"/>
    <junction id="n1" type="priority" x="1200.00" y="0.00" incLanes="e1_0" intLanes=":n1_0_0" shape="1200.00,0.00 1200.00,-3.20 1200.00,0.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="n2" type="priority" x="2200.00" y="0.00" incLanes="e2_0" intLanes=":n2_0_0" shape="2200.00,0.00 2200.00,-3.20 2200.00,0.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="n3" type="priority" x="3400.00" y="0.00" incLanes="e3_0" intLanes=":n3_0_0" shape="3400.00,0.00 3400.00,-3.20 3400.00,0.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="n4" type="dead_end" x="4600.00" y="0.00" incLanes="e4_0" intLanes="" shape="4600.00,-3.20 4600.00,0.00"/>

    <connection from="e1" to="e2" fromLane="0" toLane="0" via=":n1_0_0" dir="s" state="M"/>
    <connection from="e2" to="e3" fromLane="0" toLane="0" via=":n2_0_0" dir="s" state="M"/>
    <connection from="e3" to="e4" fromLane="0" toLane="0" via=":n3_0_0" dir="s" state="M"/>

    <connection from=":n1_0" to="e2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n2_0" to="e3" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":n3_0" to="e4" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
