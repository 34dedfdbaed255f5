<?xml version="1.0" encoding="UTF-8"?>
<!-- a user's corridor (issue 28): four single-lane edges, 4.2 km -->
<nodes>
    <node id="w" x="0" y="0"/>
    <node id="a" x="1200" y="0"/>
    <node id="b" x="2000" y="40"/>
    <node id="c" x="3000" y="40"/>
    <node id="e" x="4200" y="0"/>
</nodes>
