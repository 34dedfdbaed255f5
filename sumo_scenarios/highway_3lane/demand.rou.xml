<?xml version="1.0" encoding="UTF-8"?>
<!-- Mixed traffic on a 3-lane highway with an on-ramp: all four types on the main line, humans
     and ACC cars from the ramp; SUMO's LC2013 lane-change model for every vehicle.  Types
     from platoonctl.type params on the vTypes (no type map needed).  300 vehicles. -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="human" carFollowModel="IDM" laneChangeModel="LC2013" sigma="0.5" tau="1.6" accel="1.2" decel="2.5" length="4.7" minGap="2" speedDev="0.1">
        <param key="platoonctl.type" value="HV"/>
    </vType>
    <vType id="connected_human" carFollowModel="IDM" laneChangeModel="LC2013" sigma="0.5" tau="1.6" accel="1.2" decel="2.5" length="4.7" minGap="2" speedDev="0.1">
        <param key="platoonctl.type" value="CHV"/>
    </vType>
    <vType id="acc" carFollowModel="ACC" laneChangeModel="LC2013" tau="1.4" accel="1.2" decel="2.5" length="4.7" minGap="2" speedDev="0.05">
        <param key="platoonctl.type" value="AV"/>
    </vType>
    <vType id="cacc" carFollowModel="CACC" laneChangeModel="LC2013" tau="1.0" accel="1.2" decel="2.5" length="4.7" minGap="2" speedDev="0.05">
        <param key="platoonctl.type" value="CAV"/>
    </vType>
    <vTypeDistribution id="mix" vTypes="human connected_human acc cacc" probabilities="0.25 0.25 0.25 0.25"/>
    <vTypeDistribution id="ramp_mix" vTypes="human acc" probabilities="0.5 0.5"/>
    <route id="through" edges="main_in accel main_out"/>
    <route id="from_ramp" edges="ramp accel main_out"/>
    <flow id="main" type="mix" route="through" begin="0" end="270" number="270" departLane="random" departSpeed="desired"/>
    <flow id="onramp" type="ramp_mix" route="from_ramp" begin="10" end="270" number="30" departLane="0" departSpeed="desired"/>
</routes>
