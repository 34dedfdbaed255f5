<?xml version="1.0" encoding="UTF-8"?>
<!-- A route over three single-lane edges with junctions between them; vehicles leave at the
     end of e3.  Types from platoonctl.type params on the vTypes (no type map needed). -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="human" carFollowModel="IDM" sigma="0.5" tau="1.6" accel="1.2" decel="2.5" length="4.7" minGap="2">
        <param key="platoonctl.type" value="HV"/>
    </vType>
    <vType id="connected_human" carFollowModel="IDM" sigma="0.5" tau="1.6" accel="1.2" decel="2.5" length="4.7" minGap="2">
        <param key="platoonctl.type" value="CHV"/>
    </vType>
    <vType id="acc" carFollowModel="ACC" tau="1.4" accel="1.2" decel="2.5" length="4.7" minGap="2">
        <param key="platoonctl.type" value="AV"/>
    </vType>
    <vType id="cacc" carFollowModel="CACC" tau="1.0" accel="1.2" decel="2.5" length="4.7" minGap="2">
        <param key="platoonctl.type" value="CAV"/>
    </vType>
    <vTypeDistribution id="mix" vTypes="human connected_human acc cacc" probabilities="0.25 0.25 0.25 0.25"/>
    <route id="through" edges="e1 e2 e3"/>
    <flow id="f" type="mix" route="through" begin="0" end="120" vehsPerHour="1200" departSpeed="desired"/>
    <trip id="late_cav" type="cacc" depart="60" from="e1" to="e3" departSpeed="desired"/>
</routes>
