<!-- lamp-room: a closed room lit only by a floor lamp whose disk shines at the ceiling. No
     light reaches the floor, the walls or the objects directly from the lamp: everything the
     camera sees is lit by the ceiling's reflection (indirect light, most paths several bounces
     long). A glossy floor, a rough gold sphere and a rough copper bowl-like block on a table,
     diffuse walls of three colours. Ours, CC0 (see SOURCE.md). -->
<scene version="3.0.0">
    <default name="spp" value="64"/>
    <default name="resx" value="320"/>
    <default name="resy" value="180"/>

    <integrator type="path">
        <integer name="max_depth" value="12"/>
        <integer name="rr_depth" value="5"/>
    </integrator>

    <sensor type="perspective">
        <float name="fov" value="72"/>
        <string name="fov_axis" value="x"/>
        <transform name="to_world">
            <lookat origin="-0.6, 1.55, 2.3" target="0.3, 1.15, -2.5" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$resx"/>
            <integer name="height" value="$resy"/>
            <rfilter type="box"/>
            <string name="pixel_format" value="rgb"/>
        </film>
    </sensor>

    <bsdf type="twosided" id="white">
        <bsdf type="diffuse"><rgb name="reflectance" value="0.78, 0.78, 0.76"/></bsdf>
    </bsdf>
    <bsdf type="twosided" id="ochre">
        <bsdf type="diffuse"><rgb name="reflectance" value="0.72, 0.52, 0.28"/></bsdf>
    </bsdf>
    <bsdf type="twosided" id="teal">
        <bsdf type="diffuse"><rgb name="reflectance" value="0.22, 0.45, 0.48"/></bsdf>
    </bsdf>
    <bsdf type="twosided" id="dark">
        <bsdf type="diffuse"><rgb name="reflectance" value="0.08, 0.08, 0.08"/></bsdf>
    </bsdf>
    <bsdf type="roughplastic" id="floor">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.08"/>
        <boolean name="nonlinear" value="true"/>
        <rgb name="diffuse_reflectance" value="0.35, 0.22, 0.14"/>
    </bsdf>
    <bsdf type="roughplastic" id="table">
        <string name="distribution" value="ggx"/>
        <float name="alpha" value="0.2"/>
        <rgb name="diffuse_reflectance" value="0.6, 0.6, 0.58"/>
    </bsdf>
    <bsdf type="roughconductor" id="gold">
        <string name="distribution" value="ggx"/>
        <string name="material" value="Au"/>
        <float name="alpha" value="0.1"/>
    </bsdf>
    <bsdf type="roughconductor" id="copper">
        <string name="distribution" value="ggx"/>
        <string name="material" value="Cu"/>
        <float name="alpha" value="0.25"/>
    </bsdf>

    <!-- the room: 6 (x) by 3 (y) by 5 (z), floor at y = 0 -->
    <shape type="rectangle">
        <transform name="to_world"><scale x="3" y="2.5" z="1"/><rotate x="1" angle="-90"/></transform>
        <ref id="floor"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="3" y="2.5" z="1"/><rotate x="1" angle="90"/><translate y="3"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="3" y="1.5" z="1"/><translate y="1.5" z="-2.5"/></transform>
        <ref id="ochre"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="3" y="1.5" z="1"/><rotate y="1" angle="180"/><translate y="1.5" z="2.5"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="2.5" y="1.5" z="1"/><rotate y="1" angle="90"/><translate x="-3" y="1.5"/></transform>
        <ref id="teal"/>
    </shape>
    <shape type="rectangle">
        <transform name="to_world"><scale x="2.5" y="1.5" z="1"/><rotate y="1" angle="-90"/><translate x="3" y="1.5"/></transform>
        <ref id="white"/>
    </shape>

    <!-- the floor lamp in the far left corner: a base, a pole, a head, and its disk facing up -->
    <shape type="cube">
        <transform name="to_world"><scale x="0.2" y="0.03" z="0.2"/><translate x="-2.2" y="0.03" z="-1.8"/></transform>
        <ref id="dark"/>
    </shape>
    <shape type="cube">
        <transform name="to_world"><scale x="0.025" y="0.85" z="0.025"/><translate x="-2.2" y="0.9" z="-1.8"/></transform>
        <ref id="dark"/>
    </shape>
    <shape type="cube">
        <transform name="to_world"><scale x="0.22" y="0.04" z="0.22"/><translate x="-2.2" y="1.76" z="-1.8"/></transform>
        <ref id="dark"/>
    </shape>
    <shape type="disk">
        <transform name="to_world"><scale value="0.18"/><rotate x="1" angle="-90"/><translate x="-2.2" y="1.81" z="-1.8"/></transform>
        <emitter type="area"><rgb name="radiance" value="200, 175, 135"/></emitter>
    </shape>

    <!-- a table with a gold sphere and a copper block on it -->
    <shape type="cube">
        <transform name="to_world"><scale x="0.8" y="0.03" z="0.5"/><translate x="0.4" y="0.72" z="-0.9"/></transform>
        <ref id="table"/>
    </shape>
    <shape type="cube">
        <transform name="to_world"><scale x="0.6" y="0.35" z="0.3"/><translate x="0.4" y="0.35" z="-0.9"/></transform>
        <ref id="white"/>
    </shape>
    <shape type="sphere">
        <point name="center" x="0.15" y="0.99" z="-0.85"/>
        <float name="radius" value="0.24"/>
        <ref id="gold"/>
    </shape>
    <shape type="cube">
        <transform name="to_world"><rotate y="1" angle="30"/><scale x="0.16" y="0.14" z="0.16"/><translate x="0.8" y="0.89" z="-1.0"/></transform>
        <ref id="copper"/>
    </shape>

    <!-- a low cabinet on the right wall and a box on the floor -->
    <shape type="cube">
        <transform name="to_world"><scale x="0.3" y="0.45" z="0.9"/><translate x="2.65" y="0.45" z="-0.6"/></transform>
        <ref id="teal"/>
    </shape>
    <shape type="cube">
        <transform name="to_world"><rotate y="1" angle="-20"/><scale x="0.3" y="0.3" z="0.3"/><translate x="-1.2" y="0.3" z="0.2"/></transform>
        <ref id="ochre"/>
    </shape>
</scene>
