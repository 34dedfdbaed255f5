<?xml version="1.0" encoding="UTF-8"?>
<nodes>
    <node id="a" x="0" y="0"/>
    <node id="b" x="1500" y="0"/>
</nodes>
