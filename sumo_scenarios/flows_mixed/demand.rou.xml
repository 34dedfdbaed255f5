<?xml version="1.0" encoding="UTF-8"?>
<!-- A plain SUMO scenario as a researcher might have it: own vType names, four flows over
     300 s, human drivers with sigma 0.5; no platoonctl params (run it with
     the type map in types.toml: sumo_scenarios/flows_mixed/types.toml, see sumo_scenarios/README.md). -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="passenger" carFollowModel="IDM" sigma="0.5" tau="1.6" accel="1.2" decel="2.5" length="4.7" minGap="2" speedDev="0.1" color="0.6,0.6,0.6"/>
    <vType id="connected_driver" carFollowModel="IDM" sigma="0.5" tau="1.6" accel="1.2" decel="2.5" length="4.7" minGap="2" speedDev="0.1" color="0,0.8,0.2"/>
    <vType id="acc_car" carFollowModel="ACC" tau="1.4" accel="1.2" decel="2.5" length="4.7" minGap="2" speedDev="0.05" color="1,0.6,0"/>
    <vType id="cav_cacc" carFollowModel="CACC" tau="1.0" accel="1.2" decel="2.5" length="4.7" minGap="2" speedDev="0.05" color="0,0.6,1"/>
    <route id="main" edges="highway"/>
    <flow id="hv" type="passenger" route="main" begin="0" end="300" vehsPerHour="300" departSpeed="max" departPos="base"/>
    <flow id="chv" type="connected_driver" route="main" begin="1" end="300" vehsPerHour="300" departSpeed="max" departPos="base"/>
    <flow id="av" type="acc_car" route="main" begin="2" end="300" vehsPerHour="300" departSpeed="max" departPos="base"/>
    <flow id="cav" type="cav_cacc" route="main" begin="3" end="300" vehsPerHour="300" departSpeed="max" departPos="base"/>
</routes>
