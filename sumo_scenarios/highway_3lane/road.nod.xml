<?xml version="1.0" encoding="UTF-8"?>
<nodes>
    <node id="west" x="0" y="0"/>
    <node id="merge" x="2000" y="0" type="priority"/>
    <node id="drop" x="2300" y="0" type="priority"/>
    <node id="east" x="5000" y="0"/>
    <node id="ramp_start" x="1700" y="-120"/>
</nodes>
