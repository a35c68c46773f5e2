<?xml version="1.0" ?>
<commonRoad benchmarkID="T-1_1_T-1" commonRoadVersion="2020a" timeStepSize="0.1"></commonRoad>
