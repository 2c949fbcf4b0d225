<scene version="3.0.0">
<default name="a" value="xxxxxxxxxxxxxxxx"/>
<default name="b0" value="$a$a"/>
<default name="b1" value="$b0$b0"/>
<default name="b2" value="$b1$b1"/>
<default name="b3" value="$b2$b2"/>
<default name="b4" value="$b3$b3"/>
<default name="b5" value="$b4$b4"/>
<default name="b6" value="$b5$b5"/>
<default name="b7" value="$b6$b6"/>
<default name="b8" value="$b7$b7"/>
<default name="b9" value="$b8$b8"/>
<default name="b10" value="$b9$b9"/>
<default name="b11" value="$b10$b10"/>
<default name="b12" value="$b11$b11"/>
<default name="b13" value="$b12$b12"/>
<default name="b14" value="$b13$b13"/>
<default name="b15" value="$b14$b14"/>
<default name="b16" value="$b15$b15"/>
<default name="b17" value="$b16$b16"/>
<default name="b18" value="$b17$b17"/>
<default name="b19" value="$b18$b18"/>
<default name="b20" value="$b19$b19"/>
<default name="b21" value="$b20$b20"/>
<default name="b22" value="$b21$b21"/>
<default name="b23" value="$b22$b22"/>
</scene>
