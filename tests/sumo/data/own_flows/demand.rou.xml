<?xml version="1.0" encoding="UTF-8"?>
<!-- a plain SUMO scenario: the author's own vType names, flows, no platoonctl params -->
<routes>
    <vType id="car" carFollowModel="Krauss" sigma="0.5" accel="2.6" decel="4.5" length="4.5" minGap="2.5" color="yellow"/>
    <vType id="acc_car" carFollowModel="ACC" tau="1.2" accel="1.5" decel="3" length="4.8" minGap="2"/>
    <vType id="cacc_car" carFollowModel="CACC" accel="1.5" decel="3" length="4.8" minGap="2" speedControlGainCACC="-0.4"/>
    <vType id="conn_car" carFollowModel="IDM" tau="1.5" accel="1.2" decel="2.5" length="4.5" minGap="2" sigma="0.3"/>
    <route id="r" edges="main"/>
    <flow id="h" type="car" route="r" begin="0" end="60" vehsPerHour="240" departSpeed="desired"/>
    <flow id="a" type="acc_car" route="r" begin="2" end="60" vehsPerHour="200" departSpeed="desired"/>
    <flow id="c" type="cacc_car" route="r" begin="4" end="60" vehsPerHour="360" departSpeed="desired"/>
    <flow id="k" type="conn_car" route="r" begin="6" end="60" vehsPerHour="240" departSpeed="desired"/>
</routes>
