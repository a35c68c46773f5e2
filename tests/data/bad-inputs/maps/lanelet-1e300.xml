<?xml version="1.0" ?>
<commonRoad benchmarkID="T-1_1_T-1" commonRoadVersion="2020a" timeStepSize="0.1"><lanelet id="1"><leftBound><point><x>0.0</x><y>3.5</y></point><point><x>1e+300</x><y>3.5</y></point></leftBound><rightBound><point><x>0.0</x><y>0.0</y></point><point><x>1e+300</x><y>0.0</y></point></rightBound><laneletType>urban</laneletType></lanelet></commonRoad>
