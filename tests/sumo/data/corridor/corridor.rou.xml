<?xml version="1.0" encoding="UTF-8"?>
<!-- a user's corridor (issue 28): trucks on Krauss, sedans and robotaxis on IDM/ACC/CACC,
     several vTypes per pattern, <trip>s from in to out and one <flow>, vehicle-level
     platoonctl.type overrides (t007: a sedan that is connected, t019: a robotaxi driven as AV) -->
<routes>
    <vType id="truck_h" vClass="truck" carFollowModel="Krauss" sigma="0" tau="1.6" accel="0.8" decel="3.5" emergencyDecel="6" length="12" minGap="3" maxSpeed="23" color="0.5,0.3,0.1"/>
    <vType id="truck_a" vClass="truck" carFollowModel="Krauss" sigma="0" tau="1.2" accel="0.9" decel="3.5" emergencyDecel="6" length="14" minGap="3" maxSpeed="25" color="0.9,0.5,0.1"/>
    <vType id="sedan" carFollowModel="IDM" tau="1.5" accel="2.2" decel="4" length="4.6" minGap="2.5" speedFactor="1.05" speedDev="0" color="0.7,0.7,0.7"/>
    <vType id="sedan_old" carFollowModel="IDM" tau="1.9" accel="1.5" decel="3.5" length="4.4" minGap="2.5" delta="4" speedFactor="0.95" speedDev="0" color="0.5,0.5,0.5"/>
    <vType id="sedan_c" carFollowModel="IDM" tau="1.4" accel="2.0" decel="4" length="4.6" minGap="2.5" speedFactor="1" speedDev="0" color="0.2,0.8,0.2"/>
    <vType id="wagon_c" carFollowModel="Krauss" sigma="0" accel="1.8" decel="4" length="5.0" minGap="2.5" speedFactor="1" speedDev="0" color="0.1,0.6,0.1"/>
    <vType id="robotaxi" carFollowModel="CACC" tau="0.9" accel="2.0" decel="3.5" length="4.8" minGap="2" speedFactor="1" speedDev="0" color="0,0.6,1"/>
    <vType id="robotaxi_xl" carFollowModel="ACC" tau="1.1" accel="1.6" decel="3.5" length="5.4" minGap="2" speedFactor="1" speedDev="0" color="0,0.4,0.8"/>
    <vType id="shuttle" carFollowModel="ACC" tau="1.3" accel="1.4" decel="3" length="6.0" minGap="2" maxSpeed="24" speedFactor="1" speedDev="0" color="1,0.6,0"/>
    <!-- SUMO reads a route file in departure order: the flow (from 0 s) before the trips -->
    <flow id="taxis" type="robotaxi" begin="0" end="180" number="12" from="in" to="out" departSpeed="desired"/>
    <trip id="t000" type="sedan" depart="3.8" from="in" to="out" departSpeed="max"/>
    <trip id="t001" type="robotaxi" depart="8.0" from="in" to="out" departSpeed="desired"/>
    <trip id="t002" type="sedan" depart="12.2" from="in" to="out" departSpeed="desired"/>
    <trip id="t003" type="sedan" depart="16.1" from="in" to="out" departSpeed="max"/>
    <trip id="t004" type="robotaxi" depart="20.2" from="in" to="out" departSpeed="max"/>
    <trip id="t005" type="robotaxi" depart="24.0" from="in" to="out" departSpeed="desired"/>
    <trip id="t006" type="sedan" depart="29.5" from="in" to="out" departSpeed="max"/>
    <trip id="t007" type="sedan" depart="35.8" from="in" to="out" departSpeed="desired">
        <param key="platoonctl.type" value="CHV"/>
    </trip>
    <trip id="t008" type="robotaxi" depart="41.1" from="in" to="out" departSpeed="max"/>
    <trip id="t009" type="truck_a" depart="45.2" from="in" to="out" departSpeed="desired"/>
    <trip id="t010" type="truck_h" depart="48.9" from="in" to="out" departSpeed="max"/>
    <trip id="t011" type="sedan_old" depart="54.2" from="in" to="out" departSpeed="max"/>
    <trip id="t012" type="sedan" depart="58.8" from="in" to="out" departSpeed="desired"/>
    <trip id="t013" type="robotaxi_xl" depart="64.5" from="in" to="out" departSpeed="desired"/>
    <trip id="t014" type="truck_h" depart="68.5" from="in" to="out" departSpeed="desired"/>
    <trip id="t015" type="sedan_old" depart="74.7" from="in" to="out" departSpeed="max"/>
    <trip id="t016" type="sedan_old" depart="78.7" from="in" to="out" departSpeed="desired"/>
    <trip id="t017" type="truck_h" depart="85.0" from="in" to="out" departSpeed="max"/>
    <trip id="t018" type="sedan_c" depart="88.7" from="in" to="out" departSpeed="desired"/>
    <trip id="t019" type="robotaxi" depart="94.2" from="in" to="out" departSpeed="max">
        <param key="platoonctl.type" value="AV"/>
    </trip>
    <trip id="t020" type="sedan" depart="99.2" from="in" to="out" departSpeed="desired"/>
    <trip id="t021" type="robotaxi" depart="104.3" from="in" to="out" departSpeed="desired"/>
    <trip id="t022" type="robotaxi" depart="108.3" from="in" to="out" departSpeed="max"/>
    <trip id="t023" type="truck_a" depart="113.2" from="in" to="out" departSpeed="desired"/>
    <trip id="t024" type="sedan" depart="117.3" from="in" to="out" departSpeed="max"/>
    <trip id="t025" type="truck_h" depart="122.2" from="in" to="out" departSpeed="desired"/>
    <trip id="t026" type="shuttle" depart="126.1" from="in" to="out" departSpeed="max"/>
    <trip id="t027" type="robotaxi" depart="131.5" from="in" to="out" departSpeed="desired"/>
    <trip id="t028" type="sedan" depart="137.0" from="in" to="out" departSpeed="max"/>
    <trip id="t029" type="sedan" depart="141.7" from="in" to="out" departSpeed="max"/>
    <trip id="t030" type="truck_a" depart="145.6" from="in" to="out" departSpeed="desired"/>
    <trip id="t031" type="sedan_old" depart="149.3" from="in" to="out" departSpeed="max"/>
    <trip id="t032" type="sedan" depart="155.2" from="in" to="out" departSpeed="desired"/>
    <trip id="t033" type="shuttle" depart="160.3" from="in" to="out" departSpeed="desired"/>
    <trip id="t034" type="wagon_c" depart="166.5" from="in" to="out" departSpeed="desired"/>
    <trip id="t035" type="sedan" depart="172.2" from="in" to="out" departSpeed="desired"/>
    <trip id="t036" type="shuttle" depart="176.5" from="in" to="out" departSpeed="desired"/>
    <trip id="t037" type="shuttle" depart="181.7" from="in" to="out" departSpeed="desired"/>
    <trip id="t038" type="sedan_c" depart="186.8" from="in" to="out" departSpeed="max"/>
    <trip id="t039" type="wagon_c" depart="192.2" from="in" to="out" departSpeed="desired"/>
</routes>
