<?xml version="1.0" encoding="UTF-8"?>
<nodes>
    <node id="n0" x="0" y="0"/>
    <node id="n1" x="1200" y="0"/>
    <node id="n2" x="2200" y="0"/>
    <node id="n3" x="3400" y="0"/>
    <node id="n4" x="4600" y="0"/>
</nodes>
