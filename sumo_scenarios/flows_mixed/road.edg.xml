<?xml version="1.0" encoding="UTF-8"?>
<edges>
    <edge id="highway" from="west" to="east" numLanes="1" speed="27.78"/>
</edges>
