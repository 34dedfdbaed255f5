<?xml version="1.0" encoding="UTF-8"?>
<!-- a user's scenario unlike the shipped ones: trucks (accel 0.7-0.8, maxSpeed 25, length 12),
     Krauss humans with sigma 0.6, <trip>s over 240 s with departSpeed max/desired, a
     vehicle-level platoonctl.type override on every 11th trip -->
<routes>
    <vType id="car" carFollowModel="Krauss" sigma="0.6" accel="2.6" decel="4.5" length="4.5" minGap="2.5"/>
    <vType id="cav_car" carFollowModel="Krauss" accel="2.0" decel="4" emergencyDecel="8" length="4.5" minGap="2"/>
    <vType id="acc_car" carFollowModel="ACC" accel="1.5" decel="3" length="4.8" minGap="2" maxSpeed="33"/>
    <vType id="chv_car" carFollowModel="IDM" accel="1.2" decel="2.5" length="4.5" minGap="2" sigma="0.3"/>
    <vType id="truck" vClass="truck" carFollowModel="Krauss" sigma="0.6" accel="0.7" decel="3" emergencyDecel="6" length="12" minGap="3" maxSpeed="25"/>
    <vType id="cav_truck" vClass="truck" carFollowModel="Krauss" accel="0.8" decel="3" emergencyDecel="6" length="12" minGap="3" maxSpeed="25"/>
    <trip id="t000" type="cav_truck" depart="1.9" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t001" type="car" depart="4.1" from="e1" to="e4" departSpeed="max"/>
    <trip id="t002" type="cav_truck" depart="9.2" from="e1" to="e4" departSpeed="max"/>
    <trip id="t003" type="car" depart="12.2" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t004" type="car" depart="16.5" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t005" type="car" depart="21.7" from="e1" to="e4" departSpeed="max">
        <param key="platoonctl.type" value="CAV"/>
    </trip>
    <trip id="t006" type="cav_car" depart="25.3" from="e1" to="e4" departSpeed="max"/>
    <trip id="t007" type="chv_car" depart="28.1" from="e1" to="e4" departSpeed="max"/>
    <trip id="t008" type="car" depart="33.1" from="e1" to="e4" departSpeed="max"/>
    <trip id="t009" type="truck" depart="36.8" from="e1" to="e4" departSpeed="max"/>
    <trip id="t010" type="truck" depart="41.1" from="e1" to="e4" departSpeed="max"/>
    <trip id="t011" type="car" depart="45.2" from="e1" to="e4" departSpeed="max"/>
    <trip id="t012" type="cav_truck" depart="48.2" from="e1" to="e4" departSpeed="max"/>
    <trip id="t013" type="car" depart="53.2" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t014" type="chv_car" depart="57.6" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t015" type="acc_car" depart="60.7" from="e1" to="e4" departSpeed="max"/>
    <trip id="t016" type="cav_car" depart="65.4" from="e1" to="e4" departSpeed="max">
        <param key="platoonctl.type" value="CAV"/>
    </trip>
    <trip id="t017" type="car" depart="69.1" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t018" type="cav_truck" depart="73.5" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t019" type="car" depart="76.2" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t020" type="cav_car" depart="81.5" from="e1" to="e4" departSpeed="max"/>
    <trip id="t021" type="acc_car" depart="84.8" from="e1" to="e4" departSpeed="max"/>
    <trip id="t022" type="cav_truck" depart="88.7" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t023" type="acc_car" depart="93.2" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t024" type="car" depart="97.7" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t025" type="acc_car" depart="101.4" from="e1" to="e4" departSpeed="max"/>
    <trip id="t026" type="car" depart="105.5" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t027" type="acc_car" depart="108.6" from="e1" to="e4" departSpeed="desired">
        <param key="platoonctl.type" value="CAV"/>
    </trip>
    <trip id="t028" type="cav_truck" depart="112.0" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t029" type="cav_truck" depart="116.3" from="e1" to="e4" departSpeed="max"/>
    <trip id="t030" type="acc_car" depart="120.1" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t031" type="cav_car" depart="125.5" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t032" type="chv_car" depart="129.8" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t033" type="car" depart="132.3" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t034" type="truck" depart="137.8" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t035" type="truck" depart="141.4" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t036" type="chv_car" depart="145.9" from="e1" to="e4" departSpeed="max"/>
    <trip id="t037" type="car" depart="148.4" from="e1" to="e4" departSpeed="max"/>
    <trip id="t038" type="cav_car" depart="152.0" from="e1" to="e4" departSpeed="max">
        <param key="platoonctl.type" value="CAV"/>
    </trip>
    <trip id="t039" type="truck" depart="156.6" from="e1" to="e4" departSpeed="max"/>
    <trip id="t040" type="chv_car" depart="161.1" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t041" type="cav_car" depart="165.4" from="e1" to="e4" departSpeed="max"/>
    <trip id="t042" type="acc_car" depart="169.8" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t043" type="chv_car" depart="172.8" from="e1" to="e4" departSpeed="max"/>
    <trip id="t044" type="acc_car" depart="177.3" from="e1" to="e4" departSpeed="max"/>
    <trip id="t045" type="cav_car" depart="180.1" from="e1" to="e4" departSpeed="max"/>
    <trip id="t046" type="acc_car" depart="184.3" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t047" type="car" depart="188.2" from="e1" to="e4" departSpeed="max"/>
    <trip id="t048" type="car" depart="193.9" from="e1" to="e4" departSpeed="max"/>
    <trip id="t049" type="car" depart="197.7" from="e1" to="e4" departSpeed="desired">
        <param key="platoonctl.type" value="CAV"/>
    </trip>
    <trip id="t050" type="cav_car" depart="201.3" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t051" type="cav_truck" depart="204.9" from="e1" to="e4" departSpeed="max"/>
    <trip id="t052" type="acc_car" depart="210.0" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t053" type="acc_car" depart="213.0" from="e1" to="e4" departSpeed="max"/>
    <trip id="t054" type="cav_car" depart="216.2" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t055" type="truck" depart="221.0" from="e1" to="e4" departSpeed="max"/>
    <trip id="t056" type="car" depart="224.4" from="e1" to="e4" departSpeed="desired"/>
    <trip id="t057" type="cav_car" depart="229.4" from="e1" to="e4" departSpeed="max"/>
    <trip id="t058" type="truck" depart="234.0" from="e1" to="e4" departSpeed="max"/>
    <trip id="t059" type="truck" depart="237.0" from="e1" to="e4" departSpeed="max"/>
</routes>
