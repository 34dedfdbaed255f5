<?xml version="1.0" encoding="UTF-8"?>
<nodes>
    <node id="n0" x="0" y="0"/>
    <node id="n1" x="1500" y="0" type="priority"/>
    <node id="n2" x="3000" y="0" type="priority"/>
    <node id="n3" x="4500" y="0"/>
</nodes>
