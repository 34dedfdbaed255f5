<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-25T06:41:46.043045+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="corridor.nod.xml"/>
        <edge-files value="corridor.edg.xml"/>
    </input>

    <output>
        <output-file value="corridor.net.xml"/>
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

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,4200.00,40.00" origBoundary="0.00,0.00,4200.00,40.00" projParameter="!"/>

    <edge id=":a_0" function="internal">
        <lane id=":a_0_0" index="0" speed="25.00" length="0.10" shape="1200.00,-1.60 1200.08,-1.60"/>
    </edge>
    <edge id=":b_0" function="internal">
        <lane id=":b_0_0" index="0" speed="23.61" length="0.18" shape="1999.95,38.40 2000.13,38.40"/>
    </edge>
    <edge id=":c_0" function="internal">
        <lane id=":c_0_0" index="0" speed="26.39" length="0.24" shape="2999.85,38.40 3000.10,38.40"/>
    </edge>

    <edge id="bridge" from="b" to="c" priority="-1">
        <lane id="bridge_0" index="0" speed="25.00" length="999.72" shape="2000.13,38.40 2999.85,38.40"/>
    </edge>
    <edge id="in" from="w" to="a" priority="-1">
        <lane id="in_0" index="0" speed="27.78" length="1200.00" shape="0.00,-1.60 1200.00,-1.60"/>
    </edge>
    <edge id="out" from="c" to="e" priority="-1">
        <lane id="out_0" index="0" speed="27.78" length="1200.52" shape="3000.10,38.40 4199.95,-1.60"/>
    </edge>
    <edge id="town" from="a" to="b" priority="-1">
        <lane id="town_0" index="0" speed="22.22" length="800.87" shape="1200.08,-1.60 1999.95,38.40"/>
    </edge>

    <junction id="a" type="priority" x="1200.00" y="0.00" incLanes="in_0" intLanes=":a_0_0" shape="1200.05,0.00 1200.21,-3.19 1199.95,-3.20 1199.95,0.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="b" type="priority" x="2000.00" y="40.00" incLanes="town_0" intLanes=":b_0_0" shape="2000.13,40.00 2000.13,36.80 1999.87,39.99">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="c" type="priority" x="3000.00" y="40.00" incLanes="bridge_0" intLanes=":c_0_0" shape="3000.15,40.00 3000.04,36.80 2999.85,36.80 2999.85,40.00">
        <request index="0" response="0" foes="0" cont="0"/>
    </junction>
    <junction id="e" type="dead_end" x="4200.00" y="0.00" incLanes="out_0" intLanes="" shape="4199.89,-3.20 4200.00,-0.00"/>
    <junction id="w" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-3.20"/>

    <connection from="bridge" to="out" fromLane="0" toLane="0" via=":c_0_0" dir="s" state="M"/>
    <connection from="in" to="town" fromLane="0" toLane="0" via=":a_0_0" dir="s" state="M"/>
    <connection from="town" to="bridge" fromLane="0" toLane="0" via=":b_0_0" dir="s" state="M"/>

    <connection from=":a_0" to="town" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":b_0" to="bridge" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":c_0" to="out" fromLane="0" toLane="0" dir="s" state="M"/>

</net>
