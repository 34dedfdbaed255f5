<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-25T06:47:57.003793+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="road.nod.xml"/>
        <edge-files value="road.edg.xml"/>
        <connection-files value="road.con.xml"/>
    </input>

    <output>
        <output-file value="net.net.xml"/>
    </output>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,120.00" convBoundary="0.00,0.00,5000.00,120.00" origBoundary="0.00,-120.00,5000.00,0.00" projParameter="!"/>

    <edge id=":drop_0" function="internal">
        <lane id=":drop_0_0" index="0" speed="30.00" length="8.00" shape="2296.00,112.00 2304.00,112.00"/>
        <lane id=":drop_0_1" index="1" speed="30.00" length="8.00" shape="2296.00,115.20 2304.00,115.20"/>
        <lane id=":drop_0_2" index="2" speed="30.00" length="8.00" shape="2296.00,118.40 2304.00,118.40"/>
    </edge>
    <edge id=":merge_0" function="internal">
        <lane id=":merge_0_0" index="0" speed="13.07" length="3.59" shape="1974.63,108.13 1975.62,108.51 1976.33,108.71 1977.05,108.79 1978.12,108.80"/>
    </edge>
    <edge id=":merge_1" function="internal">
        <lane id=":merge_1_0" index="0" speed="30.00" length="3.62" shape="1974.50,112.00 1978.12,112.00"/>
        <lane id=":merge_1_1" index="1" speed="30.00" length="3.62" shape="1974.50,115.20 1978.12,115.20"/>
        <lane id=":merge_1_2" index="2" speed="30.00" length="3.62" shape="1974.50,118.40 1978.12,118.40"/>
    </edge>

    <edge id="accel" from="merge" to="drop" priority="-1">
        <lane id="accel_0" index="0" speed="30.00" length="317.88" acceleration="1" shape="1978.12,108.80 2296.00,108.80"/>
        <lane id="accel_1" index="1" speed="30.00" length="317.88" shape="1978.12,112.00 2296.00,112.00"/>
        <lane id="accel_2" index="2" speed="30.00" length="317.88" shape="1978.12,115.20 2296.00,115.20"/>
        <lane id="accel_3" index="3" speed="30.00" length="317.88" shape="1978.12,118.40 2296.00,118.40"/>
    </edge>
    <edge id="main_in" from="west" to="merge" priority="-1">
        <lane id="main_in_0" index="0" speed="30.00" length="1974.50" shape="0.00,112.00 1974.50,112.00"/>
        <lane id="main_in_1" index="1" speed="30.00" length="1974.50" shape="0.00,115.20 1974.50,115.20"/>
        <lane id="main_in_2" index="2" speed="30.00" length="1974.50" shape="0.00,118.40 1974.50,118.40"/>
    </edge>
    <edge id="main_out" from="drop" to="east" priority="-1">
        <lane id="main_out_0" index="0" speed="30.00" length="2696.00" shape="2304.00,112.00 5000.00,112.00"/>
        <lane id="main_out_1" index="1" speed="30.00" length="2696.00" shape="2304.00,115.20 5000.00,115.20"/>
        <lane id="main_out_2" index="2" speed="30.00" length="2696.00" shape="2304.00,118.40 5000.00,118.40"/>
    </edge>
    <edge id="ramp" from="ramp_start" to="merge" priority="-1">
        <lane id="ramp_0" index="0" speed="25.00" length="295.14" shape="1700.59,-1.49 1974.63,108.13"/>
    </edge>

    <junction id="drop" type="priority" x="2300.00" y="120.00" incLanes="accel_0 accel_1 accel_2 accel_3" intLanes=":drop_0_0 :drop_0_1 :drop_0_2" shape="2304.00,120.00 2304.00,110.40 2300.97,109.57 2299.03,108.03 2297.79,107.44 2296.00,107.20 2296.00,120.00">
        <request index="0" response="000" foes="000" cont="0"/>
        <request index="1" response="000" foes="000" cont="0"/>
        <request index="2" response="000" foes="000" cont="0"/>
    </junction>
    <junction id="east" type="dead_end" x="5000.00" y="120.00" incLanes="main_out_0 main_out_1 main_out_2" intLanes="" shape="5000.00,110.40 5000.00,120.00"/>
    <junction id="merge" type="priority" x="2000.00" y="120.00" incLanes="ramp_0 main_in_0 main_in_1 main_in_2" intLanes=":merge_0_0 :merge_1_0 :merge_1_1 :merge_1_2" shape="1978.12,120.00 1978.12,107.20 1977.02,107.18 1976.63,107.13 1976.25,107.03 1975.81,106.87 1975.22,106.64 1974.04,109.61 1974.50,110.40 1974.50,120.00">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0000" cont="0"/>
        <request index="2" response="0000" foes="0000" cont="0"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="ramp_start" type="dead_end" x="1700.00" y="0.00" incLanes="" intLanes="" shape="1700.00,0.00 1701.19,-2.97"/>
    <junction id="west" type="dead_end" x="0.00" y="120.00" incLanes="" intLanes="" shape="0.00,120.00 0.00,110.40"/>

    <connection from="accel" to="main_out" fromLane="1" toLane="0" via=":drop_0_0" dir="s" state="M"/>
    <connection from="accel" to="main_out" fromLane="2" toLane="1" via=":drop_0_1" dir="s" state="M"/>
    <connection from="accel" to="main_out" fromLane="3" toLane="2" via=":drop_0_2" dir="s" state="M"/>
    <connection from="main_in" to="accel" fromLane="0" toLane="1" via=":merge_1_0" dir="s" state="M"/>
    <connection from="main_in" to="accel" fromLane="1" toLane="2" via=":merge_1_1" dir="s" state="M"/>
    <connection from="main_in" to="accel" fromLane="2" toLane="3" via=":merge_1_2" dir="s" state="M"/>
    <connection from="ramp" to="accel" fromLane="0" toLane="0" via=":merge_0_0" dir="s" state="M"/>

    <connection from=":drop_0" to="main_out" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":drop_0" to="main_out" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":drop_0" to="main_out" fromLane="2" toLane="2" dir="s" state="M"/>
    <connection from=":merge_0" to="accel" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":merge_1" to="accel" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":merge_1" to="accel" fromLane="1" toLane="2" dir="s" state="M"/>
    <connection from=":merge_1" to="accel" fromLane="2" toLane="3" dir="s" state="M"/>

</net>
