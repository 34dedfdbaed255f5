<?xml version="1.0" encoding="UTF-8"?>
<!-- The cut-in: eight CAVs in the right lane (lane 0) form a platoon (spaced at its 1.16 s equilibrium gap at 25 m/s, so that it does not stretch); a human driver beside
     them in the left lane is forced into the gap between cav3 and cav4 at 40 s (scenario.json
     "lane_changes", platoonctl.sumo.events).  The human is an aggressive driver (tau 0.9 s): it accepts the short gap. No lane changes of their own (sigma 0, one
     speed for all): what happens after the cut-in is the controller's doing. -->
<routes xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/routes_file.xsd">
    <vType id="cacc" carFollowModel="CACC" tau="1.0" accel="1.5" decel="4.5" emergencyDecel="9" length="5" minGap="2" speedFactor="1" speedDev="0" lcStrategic="0" lcSpeedGain="0" lcKeepRight="0">
        <param key="platoonctl.type" value="CAV"/>
    </vType>
    <route id="r" edges="road"/>
    <vType id="human" carFollowModel="IDM" tau="0.9" accel="1.5" decel="4.5" emergencyDecel="9" length="5" minGap="2" sigma="0" speedFactor="1" speedDev="0" lcStrategic="0" lcSpeedGain="0" lcKeepRight="0">
        <param key="platoonctl.type" value="HV"/>
    </vType>
    <vehicle id="cav0" route="r" type="cacc" depart="0" departLane="0" departPos="400" departSpeed="25"/>
    <vehicle id="cav1" route="r" type="cacc" depart="0" departLane="0" departPos="366" departSpeed="25"/>
    <vehicle id="cav2" route="r" type="cacc" depart="0" departLane="0" departPos="332" departSpeed="25"/>
    <vehicle id="cav3" route="r" type="cacc" depart="0" departLane="0" departPos="298" departSpeed="25"/>
    <vehicle id="cav4" route="r" type="cacc" depart="0" departLane="0" departPos="264" departSpeed="25"/>
    <vehicle id="cav5" route="r" type="cacc" depart="0" departLane="0" departPos="230" departSpeed="25"/>
    <vehicle id="cav6" route="r" type="cacc" depart="0" departLane="0" departPos="196" departSpeed="25"/>
    <vehicle id="cav7" route="r" type="cacc" depart="0" departLane="0" departPos="162" departSpeed="25"/>
    <vehicle id="hv" route="r" type="human" depart="0" departLane="1" departPos="281" departSpeed="25"/>
</routes>
